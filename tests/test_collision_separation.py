"""Two tagged estimates that already overlap where a move starts may be moved apart, never pushed deeper.

Cluttered scene, seed 272: the screwdriver slipped and came to lean on the bottle; the bottle's estimate and the
screwdriver's (lying flat) overlapped by 6 mm where they stood. Picking the bottle up was refused at 8 % of
the rise ("held bottle 6 mm into the screwdriver"): a point of the bottle's base that starts at the screwdriver's
underside passes through its middle as it rises, deeper point by point, though the overlap never grows.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.manipulation import manipulation
from arrc_bt.objects import load_objects
from arrc_bt.safety import Refusal, gate_linear
from arrc_bt.safety.collision import Obstacles, ToolModel, check_swept

CFG = load_config()
LIB = load_objects(CFG.objects_file)
OFFSET = tuple(CFG.gripper.tcp_offset_mm)
TABLE_Z = LIB.table.top_z_mm
SETTINGS = manipulation(CFG).collision
BOTTLE_XY = (450.0, 0.0)
GRASP_Z = TABLE_Z + LIB["bottle"].grasp.height_mm
RADIUS = 33.0                                             # the bottle's body
HALF_HANDLE = 18.0                                        # the screwdriver handle's half width


def _world(overlap_mm: float, settings=SETTINGS) -> Obstacles:
    """The screwdriver lying along y beside the bottle's body, its handle's side ``overlap_mm`` into it."""
    (cx, cy), (sx, sy) = LIB.table.center_xy_mm, LIB.table.size_mm[:2]
    world = Obstacles(TABLE_Z, ((cx - sx / 2, cy - sy / 2), (cx + sx / 2, cy + sy / 2)), settings)
    x = BOTTLE_XY[0] + RADIUS + HALF_HANDLE - overlap_mm
    world.add_object("screwdriver", LIB["screwdriver"], kin.pose((x, 35.0, TABLE_Z), (0.0, 0.0, 90.0)))
    return world


def _held_bottle() -> ToolModel:
    in_tcp = kin.pose((0.0, 0.0, LIB["bottle"].grasp.height_mm), (180.0, 0.0, 0.0))   # upright, base on the table
    return ToolModel.build(CFG, 36.0, ("bottle", LIB["bottle"], in_tcp))


def _check(world: Obstacles, goal: tuple[float, float, float]) -> list:
    q = kin.ik(kin.down_pose((*BOTTLE_XY, GRASP_Z), 0.0), np.radians(CFG.robot.poses.home_joints_deg), OFFSET).q
    traj = gate_linear(q, kin.down_pose(goal, 0.0), CFG, 50.0, OFFSET)
    heard: list = []
    check_swept(traj, OFFSET, _held_bottle(), world, heard.append)
    return heard


def test_rising_out_of_an_overlap_of_estimates_is_allowed_and_said():
    (sep,) = _check(_world(6.0), (*BOTTLE_XY, GRASP_Z + 100.0))
    assert sep.part == "held bottle" and sep.obstacle == "the screwdriver"
    assert sep.start_depth_mm == pytest.approx(6.0, abs=1.0)
    assert sep.depth_mm <= sep.start_depth_mm + SETTINGS.start_contact_slack_mm
    assert "only separates them" in sep.text()


def test_without_the_separation_rule_the_same_rise_is_refused():
    """The point-by-point rule alone (the tolerance at 0) refuses the rise: what the seed-272 run met."""
    strict = dataclasses.replace(SETTINGS, separating_depth_mm=0.0)
    with pytest.raises(Refusal, match=r"held bottle \d+ mm into the screwdriver"):
        _check(_world(6.0, strict), (*BOTTLE_XY, GRASP_Z + 100.0))


@pytest.mark.parametrize("goal, why", [
    ((BOTTLE_XY[0] + 10.0, BOTTLE_XY[1], GRASP_Z + 2.0), "pushed deeper, towards the screwdriver"),
    ((BOTTLE_XY[0], BOTTLE_XY[1] + 40.0, GRASP_Z + 2.0), "dragged along it: the overlap never shrinks"),
])
def test_a_move_that_presses_an_overlap_deeper_or_spreads_it_is_refused(goal, why):
    with pytest.raises(Refusal, match="into the screwdriver"):
        _check(_world(6.0), goal)


def test_an_overlap_deeper_than_the_estimates_noise_is_not_eased():
    deep = SETTINGS.separating_depth_mm + 4.0
    with pytest.raises(Refusal, match="into the screwdriver"):
        _check(_world(deep), (*BOTTLE_XY, GRASP_Z + 100.0))
