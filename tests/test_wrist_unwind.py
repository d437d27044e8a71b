"""A level move whose short way runs J6 into its limit unwinds the wrist the other way round instead of being
refused ("joint limit at J6 blocks the target": a multi-object carry after earlier turns wound J6 near +360 deg).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt import wrist
from arrc_bt.config import load_config
from arrc_bt.safety import gate_linear

CONFIG = load_config()
OFFSET = CONFIG.gripper.tcp_offset_mm
HOME = np.radians(CONFIG.robot.poses.home_joints_deg)


def wound(j6_deg: float) -> np.ndarray:
    """Joints with the TCP down at (400, 0, 250) mm and J6 at ``j6_deg`` (the same pose a full turn along)."""
    q = kin.ik(kin.down_pose((400.0, 0.0, 250.0)), HOME, OFFSET).q
    q[5] += round((math.radians(j6_deg) - q[5]) / (2 * math.pi)) * 2 * math.pi
    assert math.degrees(q[5]) == pytest.approx(j6_deg, abs=180.0)
    return q


def carry(q: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The executor's level move: the legs :func:`wrist.vias` gives, each gated and planned; the joints at the end."""
    for R in wrist.vias(q, goal, OFFSET, 1):
        leg = goal.copy()
        leg[:3, :3] = R
        traj = gate_linear(q, leg, CONFIG, 100.0, OFFSET)
        q = traj.joints_at(traj.duration)
    return q


@pytest.mark.parametrize("j6_deg, turn_deg", [(340.0, -60.0), (-340.0, 60.0), (300.0, -100.0)])
def test_a_carry_that_would_wind_j6_past_its_limit_unwinds_the_other_way(j6_deg, turn_deg):
    q0 = wound(j6_deg)
    T0 = kin.fk(q0, OFFSET)
    yaw0 = math.degrees(math.atan2(T0[1, 0], T0[0, 0]))
    goal = kin.down_pose((450.0, 120.0, 250.0), yaw0 + turn_deg)
    assert wrist.along_slerp(q0, goal, OFFSET) is None                  # the short way leaves the J6 limits
    q = carry(q0, goal)
    T = kin.fk(q, OFFSET)
    assert np.linalg.norm(T[:3, 3] - goal[:3, 3]) < 0.5
    assert math.degrees(float(np.linalg.norm(kin.rotation_log(T[:3, :3] @ goal[:3, :3].T)))) < 0.5
    lo, hi = kin.JOINT_LIMITS_RAD[5]
    assert lo <= q[5] <= hi and abs(q[5]) < abs(q0[5])                   # unwound, inside the limits
    assert wrist.move_time_s(q0, goal, OFFSET, CONFIG.robot.limits.max_joint_speed_deg_s) is not None


def test_the_short_way_is_kept_when_it_stays_inside_the_limits():
    q0 = wound(340.0)
    T0 = kin.fk(q0, OFFSET)
    goal = kin.down_pose((450.0, 120.0, 250.0), math.degrees(math.atan2(T0[1, 0], T0[0, 0])) + 60.0)
    short = wrist.along_slerp(q0, goal, OFFSET)
    assert short is not None
    assert carry(q0, goal)[5] == pytest.approx(short[5], abs=math.radians(1.0))
