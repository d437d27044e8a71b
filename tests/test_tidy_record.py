"""What a user of the run record and of the CLI meets: each event once, each move planned once, outputs in a
clear place, no lift offered that its own check refuses.

- The draw-out offers only lifts whose two ends its check lets through (family_occluded, seed 7: a lift to the
  room the map saw over the screwdriver's footprint, 58 mm, refused: the screwdriver sat higher in the hand).
- GO_HOME runs the legs it checked instead of planning them again.
- ``arrc scene show`` writes into a new folder under ``runs/``, never into the folder it is run from.
- A move let through only because it separates two overlapping estimates writes ``contact_separates`` once,
  when it starts (cluttered, seed 272: the bottle's rise after its grasp wrote it twice, the rise once checked
  by RETREAT_Z's draw-out test and once planned to run).

The twin's arm, the real gates and swept-volume check; the world (a height map, the neighbours' estimates) is
written here, so the situation is exact.
"""

from __future__ import annotations

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.actions.retreat_z import retreat_z
from arrc_bt.config import load_config
from arrc_bt.executor import CellExecutor
from arrc_bt.objects import load_objects
from arrc_bt.plan import validate
from arrc_bt.state import Held
from executors import executor_on, map_cells

pytestmark = pytest.mark.sim

CFG = load_config()
LIB = load_objects(CFG.objects_file)
TABLE_Z = LIB.table.top_z_mm
BOTTLE_XY = (450.0, 0.0)


def _step(action: str, **params) -> object:
    return validate({"goal": "tidy", "steps": [{"action": action, "params": params}]}, CFG).steps[0]


def _run(twin, ex: CellExecutor, script) -> None:
    for _ in script:
        twin.advance(ex.period)


def _holding_the_bottle(twin, overlap_mm: float) -> CellExecutor:
    """The bottle just grasped upright at ``BOTTLE_XY``, the screwdriver lying beside it (where this run put it
    down) with its estimate ``overlap_mm`` into the bottle's; every map cell seen, the table bare."""
    ex = executor_on(twin, CFG, objects=LIB)
    spec = LIB["bottle"]
    at = (BOTTLE_XY[0], BOTTLE_XY[1], TABLE_Z + spec.grasp.height_mm)
    res = kin.ik(kin.down_pose(at, 0.0), np.radians(CFG.robot.poses.home_joints_deg), ex.offset)
    assert res.ok, res.reason
    twin.handles.robot.reset_joints(res.q)
    pose = kin.pose((*BOTTLE_XY, TABLE_Z), (0.0, 0.0, 0.0))
    ex.state.target("bottle").pose = pose
    ex.state.held = Held("bottle", below_mm=spec.grasp.height_mm, in_tcp=np.linalg.inv(ex.tcp()) @ pose)
    radius, half_handle = 33.0, 18.0                # the bottle's body, the screwdriver handle's half width
    x = BOTTLE_XY[0] + radius + half_handle - overlap_mm
    ex.placed["screwdriver"] = kin.pose((x, 35.0, TABLE_Z), (0.0, 0.0, 90.0))
    hm = ex.height_map()
    hm.top[:], hm.known[:] = TABLE_Z, True
    return ex


def test_a_rise_that_separates_two_estimates_says_so_once(twin):
    ex = _holding_the_bottle(twin, 6.0)
    _run(twin, ex, retreat_z(ex, _step("RETREAT_Z", distance_mm=100, speed_mm_s=60)))
    seps, moves = ex.context.events.of_kind("contact_separates"), ex.context.events.of_kind("move")
    assert len(moves) == 1 and moves[0]["what"] == "retreat 100 mm"
    assert len(seps) == 1, seps
    assert seps[0]["part"] == "held bottle" and seps[0]["obstacle"] == "the screwdriver"
    assert ex.tcp()[2, 3] > TABLE_Z + LIB["bottle"].grasp.height_mm + 95.0


def test_a_plan_only_checked_writes_nothing(twin):
    """The draw-out's test of the straight rise is no move: nothing is written until a move starts."""
    ex = _holding_the_bottle(twin, 6.0)
    up = ex.tcp()
    up[2, 3] += 100.0
    ex.gated_line(up, 60.0)(ex.q())
    assert not ex.context.events.of_kind("contact_separates")



@pytest.mark.parametrize("start, legs", [((400.0, 0.0, 300.0), 1), ((600.0, 280.0, 250.0), 2)])
def test_go_home_plans_each_leg_it_checked_once(twin, monkeypatch, start, legs):
    """The legs home are planned through their gates to see whether they clear; the first is then run as
    planned, not planned again (a later leg starts where the one before settled, so it is planned from there)."""
    import arrc_bt.safety
    from arrc_bt.actions.go_home import go_home

    ex = executor_on(twin, CFG, objects=LIB)
    res = kin.ik(kin.down_pose(start, 0.0), np.radians(CFG.robot.poses.home_joints_deg), ex.offset)
    assert res.ok, res.reason
    twin.handles.robot.reset_joints(res.q)
    ex.height_map().top[:], ex.height_map().known[:] = TABLE_Z, True
    gate, planned = arrc_bt.safety.gate_joint, []
    monkeypatch.setattr(arrc_bt.safety, "gate_joint", lambda *a, **k: planned.append(a[1]) or gate(*a, **k))
    _run(twin, ex, go_home(ex, _step("GO_HOME")))
    moves = [e["what"] for e in ex.context.events.of_kind("move")]
    assert len(moves) == legs and all(m.startswith("go home") for m in moves)
    assert len(planned) == 2 * legs - 1, f"{len(planned)} plans for {legs} legs"
    home = np.radians(CFG.robot.poses.home_joints_deg)
    assert np.max(np.abs(ex.q() - home)) < np.radians(CFG.robot.executor.settle_tolerance_deg) + 1e-3


def test_scene_show_writes_into_a_new_folder_under_runs_and_says_where(tmp_path, monkeypatch, capsys):
    """Run from a checkout's root, it leaves the root as it was: the pictures go to a folder of their own."""
    from arrc_bt.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["scene", "show", "default", "--seed", "3"]) == 0
    (folder,) = (tmp_path / "runs").iterdir()
    assert [p.name for p in tmp_path.iterdir()] == ["runs"] and folder.name.startswith("scene-default-seed3-")
    assert {"overview.png", "objects.txt"} <= {p.name for p in folder.iterdir()}
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last == f"scene default (seed 3): 6 files in {folder.relative_to(tmp_path)}"


def test_scene_show_into_a_folder_that_holds_something_is_refused_unless_forced(tmp_path, capsys):
    from arrc_bt.cli import main

    (tmp_path / "notes.txt").write_text("mine")
    assert main(["scene", "show", "default", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "the folder is not empty (notes.txt)" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]
    assert main(["scene", "show", "default", "--out", str(tmp_path), "--force"]) == 0
    assert (tmp_path / "notes.txt").read_text() == "mine" and (tmp_path / "top.png").is_file()


def test_the_draw_out_offers_no_lift_its_own_check_refuses(twin):
    """The screwdriver held 8 mm higher than where it lay (its estimate low), its handle under a plate 101 mm up
    with the gap seen, a wall ahead on the way out: the slides fail at every lift, so every lift offered is tried.
    The room over the footprint (101 - 40 - 3 = 58 mm) is more than the held handle has."""
    from arrc_bt.actions.retreat_z import _first_clear

    ex = executor_on(twin, CFG, objects=LIB)
    x0, y0, grasp_x, high = 330.0, 0.0, 70.0, 8.0
    spec = LIB["screwdriver"]
    at = kin.down_pose((x0 + grasp_x, y0, TABLE_Z + spec.grasp.height_mm), spec.grasp.yaw_deg)
    res = kin.ik(at, np.radians(CFG.robot.poses.home_joints_deg), ex.offset)
    assert res.ok, res.reason
    twin.handles.robot.reset_joints(res.q)
    ex.state.target("screwdriver").pose = kin.pose((x0, y0, TABLE_Z), (0.0, 0.0, 0.0))
    in_hand = kin.pose((x0, y0, TABLE_Z + high), (0.0, 0.0, 0.0))
    ex.state.held = Held("screwdriver", below_mm=spec.grasp.height_mm - high, in_tcp=np.linalg.inv(ex.tcp()) @ in_hand)
    hm = ex.height_map()
    hm.top[:], hm.known[:] = TABLE_Z, True
    plate = map_cells(ex, (x0 - 300.0, x0 + grasp_x - 75.0), (y0 - 100.0, y0 + 100.0))
    hm.top[plate], hm.over_lo[plate], hm.base_top[plate] = TABLE_Z + 156.0, TABLE_Z + 101.0, TABLE_Z
    hm.top[map_cells(ex, (x0 + 140.0, x0 + 170.0), (y0 - 80.0, y0 + 80.0))] = TABLE_Z + 250.0    # the wall
    tried: list[str] = []
    assert _first_clear(ex, "screwdriver", ex.q(), [np.array([1.0, 0.0])], 20.0, 100.0, 60.0, tried) is None
    lifts = {t.split(" mm up")[0].rsplit(" at ", 1)[1] for t in tried}
    assert lifts == {"2", "30"}, tried                 # the usual lift and half the room; not the room itself
    assert not [t for t in tried if " 0 mm at " in t], tried      # no lift refused
