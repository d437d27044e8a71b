"""Scans that find what the task needs from anywhere: legs within the single-move limit, a coverage map of the
reachable table that says what was seen, and a search that goes on for everything the plan needs."""

from __future__ import annotations

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.actions.scan_area import joint_legs, needed_labels, sweep_order
from arrc_bt.config import load_config
from arrc_bt.coverage import CoverageMap
from arrc_bt.objects import load_objects
from arrc_bt.perception import hand_eye_matrix
from arrc_bt.plan import validate

CONFIG = load_config()
TABLE = load_objects(CONFIG.objects_file).table
OFFSET = tuple(CONFIG.gripper.tcp_offset_mm)
LIMIT = CONFIG.robot.executor.single_move_leg_factor * CONFIG.limits.max_single_move_mm


def _map(*heights: float) -> CoverageMap:
    return CoverageMap.for_table(CONFIG, tuple(TABLE.center_xy_mm), tuple(TABLE.size_mm[:2]),
                                 heights or (TABLE.top_z_mm,))


def _camera(tcp: np.ndarray) -> np.ndarray:
    T_flange_tcp = np.eye(4)
    T_flange_tcp[:3, 3] = OFFSET
    return tcp @ np.linalg.inv(T_flange_tcp) @ hand_eye_matrix(CONFIG.camera.hand_eye)


@pytest.mark.parametrize("start, goal", [("LEFT", "RIGHT"), ("RIGHT", "LEFT"), ("CENTER", "RIGHT")])
def test_a_joint_move_between_far_views_is_split_into_legs_within_the_single_move_limit(start, goal):
    """LEFT -> RIGHT is a 436 mm straight move and more along its arc: every leg stays within the limit of its
    own start at every point of its path, and the last leg ends at the view."""
    views = dict(CONFIG.robot.scan.arc.views())
    q0, q1 = np.radians(views[start]), np.radians(views[goal])
    legs = joint_legs(q0, q1, OFFSET, LIMIT)
    assert np.allclose(legs[-1], q1)
    far = np.linalg.norm(kin.fk(q1, OFFSET)[:3, 3] - kin.fk(q0, OFFSET)[:3, 3]) > LIMIT
    assert (len(legs) > 1) == far
    for a, b in zip([q0, *legs[:-1]], legs):
        start_xyz = kin.fk(a, OFFSET)[:3, 3]
        path = [kin.fk(a + (b - a) * t, OFFSET)[:3, 3] for t in np.linspace(0, 1, 41)]
        assert max(np.linalg.norm(p - start_xyz) for p in path) <= CONFIG.limits.max_single_move_mm


def test_the_fixed_sweep_does_not_cover_the_table_and_added_views_do():
    """The four sweep waypoints leave part of the reachable table unseen (at a tall object's tag height
    most of all); views chosen from the map cover it."""
    tall_tag = TABLE.top_z_mm + 211.0                     # the bottle's cap
    cover = _map(TABLE.top_z_mm, tall_tag)
    h = CONFIG.robot.scan.horizontal.height_mm
    for x, y in CONFIG.robot.scan.horizontal.waypoints_xy_mm:
        cover.mark(_camera(kin.down_pose((x, y, h), 0.0)))
    assert not cover.complete
    before = cover.fraction
    ws = CONFIG.limits.workspace_mm
    poses = [kin.down_pose((float(x), float(y), h), 0.0) for x in np.linspace(ws.x[0] + 30, ws.x[1] - 30, 6)
             for y in np.linspace(ws.y[0] + 30, ws.y[1] - 30, 7)]
    for _ in range(12):
        best = cover.best_view([_camera(T) for T in poses])
        if best is None:
            break
        cover.mark(_camera(poses.pop(best)))
    assert cover.fraction > before and cover.complete, cover.to_json()
    record = cover.to_json()
    assert record["heights_mm"] == [TABLE.top_z_mm, tall_tag] and record["views"] > 4


def test_a_camera_looking_away_covers_nothing():
    cover = _map()
    up = kin.pose((400.0, 0.0, 400.0), (0.0, 0.0, 0.0))            # TCP pointing up: the camera looks at the sky
    assert cover.mark(_camera(up)) == 0 and cover.fraction == 0.0


def test_the_scan_searches_for_every_object_the_rest_of_the_plan_needs():
    """A scan for the screwdriver also looks for the tray the plan places it on, not for what is in the hand."""
    from types import SimpleNamespace

    from arrc_bt.state import TaskState

    plan = validate({"goal": "g", "steps": [
        {"action": "SCAN_AREA", "params": {"target": "screwdriver"}},
        {"action": "APPROACH_OBJECT", "params": {"target": "screwdriver"}},
        {"action": "DESCEND_TO_GRASP", "params": {"target": "screwdriver"}},
        {"action": "CLOSE_GRIPPER", "params": {}},
        {"action": "PLACE_ON", "params": {"target": "tray"}},
        {"action": "OPEN_GRIPPER", "params": {}},
        {"action": "SCAN_AREA", "params": {"target": "bottle"}},
        {"action": "PLACE_ON", "params": {"target": "box"}}]}, CONFIG)
    state = TaskState()
    state.plans.append(plan)
    ex = SimpleNamespace(state=state, held=None, objects=load_objects(CONFIG.objects_file))
    assert needed_labels(ex, plan.steps[0]) == ["screwdriver", "tray", "bottle", "box"]
    ex.held = "screwdriver"
    assert needed_labels(ex, plan.steps[6]) == ["bottle", "box"]


def test_the_sweep_keeps_its_configured_order_from_midway_and_starts_from_the_near_end_otherwise():
    """From home both ends are equally far: fp32 joints read back from a controller (a fraction of a mm off)
    must not flip the sweep, or the real cell runs another scan, and another task, than its twin."""
    ends = load_config().robot.scan.horizontal.waypoints_xy_mm
    first, last = np.asarray(ends[0], float), np.asarray(ends[-1], float)
    mid = (first + last) / 2
    towards_last = (last - first) / np.linalg.norm(last - first)
    for nudge in (-0.3, 0.0, 0.3):                                   # fp noise either way
        assert sweep_order(ends, mid + nudge * towards_last)[0] == ends[0]
    assert sweep_order(ends, last)[0] == ends[-1]                    # a second sweep, from the far end
    assert sweep_order(ends, mid + 5.0 * towards_last)[0] == ends[-1]


def _config_without_the_left_view(tmp_path):
    """The shipped config with every arc view at CENTER (from the robot's side, 55 degrees up): none of the
    fixed views reads the screwdriver's tag under the shelf's plate (the LEFT view is the one that does)."""
    import shutil
    from pathlib import Path

    folder = tmp_path / "config"
    shutil.copytree(Path(__file__).resolve().parent.parent / "config", folder)
    path = folder / "robot.yaml"
    text = path.read_text(encoding="utf-8")
    centre = "[0.0, 90.5, 0.9, 0.0, -54.6, 0.0]"
    for view in ("LEFT", "RIGHT"):
        line = next(x for x in text.splitlines() if x.strip().startswith(f"{view}: ["))
        text = text.replace(line, f"    {view}: {centre}")
    path.write_text(text, encoding="utf-8")
    return load_config(folder)


@pytest.mark.sim
def test_the_arc_scan_looks_under_the_shelf_from_its_open_side_when_its_fixed_views_do_not(tmp_path):
    """The screwdriver's tag lies under the shelf's plate: the fixed views (all from the robot's side here) do not
    read it, so the search adds oblique views aimed at what they could not see, and one of them reads it."""
    from arrc_bt.pipeline import RunOptions, Session

    config = _config_without_the_left_view(tmp_path)
    s = Session.open(config, RunOptions(scene="occluded_screwdriver", record_dir=tmp_path / "run"))
    try:
        task = s.compile(validate({"goal": "find the screwdriver", "steps": [
            {"action": "SCAN_AREA", "params": {"target": "screwdriver", "strategy": "arc", "retries": 0}}]}, config))
        result = s.runner(task).run(max_ticks=s.max_ticks())
        searched = s.context.events.of_kind("scan_search_view")
        assert result.status == "SUCCESS", (s.context.events.of_kind("failure"), searched,
                                            s.context.events.of_kind("scan_search_stopped"))
        assert searched and searched[-1]["kind"].startswith("oblique")
        (cover,) = s.context.events.of_kind("scan_coverage")
        refused = s.context.events.of_kind("scan_view_refused")
        assert cover["missing"] == [] and cover["looks"] == 3 + len(searched) - len(refused)
    finally:
        s.close()


class _FakeCell:
    """Just enough of a :class:`CellExecutor` for a scan's control flow, with a scripted safety gate: the arm's
    joints are where the last allowed leg put them, the clock advances per move and per look, and each view's
    look reads the tags ``reads`` lists for it (a look from where one was taken: what that one read), fused as
    the world model would: fresh for ``max_age_s``."""

    def __init__(self, refuse: set[str], reads: dict[str, list[str]], move_s: float = 1.0, max_age_s: float = 10.0,
                 weak: frozenset[str] = frozenset()):
        from types import SimpleNamespace

        from arrc_bt.events import EventLog
        from arrc_bt.state import TaskState

        self.config, self.objects, self.offset = CONFIG, load_objects(CONFIG.objects_file), OFFSET
        self.refuse, self.reads, self.move_s, self.max_age_s = refuse, reads, move_s, max_age_s
        self.weak = weak                                  # tags read at a confidence the world does not fuse
        self.t, self.last_seen, self.looked_at = 0.0, {}, []
        self.q_now = np.radians(dict(CONFIG.robot.scan.arc.views())["CENTER"])
        self.state, self.held, self.coverage = TaskState(), None, None
        self.tcp_cam = _camera(np.eye(4))                                # the camera in the TCP frame
        self.settings = SimpleNamespace(single_move_leg_factor=CONFIG.robot.executor.single_move_leg_factor,
                                        min_rise_mm=5.0)
        self.context = SimpleNamespace(events=EventLog(self))
        self.cell = SimpleNamespace(gripper=SimpleNamespace(state=lambda: SimpleNamespace(
            width_mm=CONFIG.gripper.max_width_mm, moving=False)))
        self.world = SimpleNamespace(estimate=self._estimate, options=SimpleNamespace(min_confidence=0.3),
                                     labels=lambda: sorted(self.last_seen))
        self._view, self.poses = None, []

    # the clock (EventLog stamps with it) and the arm
    def now(self) -> float:
        return self.t

    def q(self) -> np.ndarray:
        return self.q_now.copy()

    def tcp(self) -> np.ndarray:
        return kin.fk(self.q_now, OFFSET)

    def gated_joint(self, q, speed):
        return q

    def move(self, q, label: str):
        """The scripted gate: a leg of a refused view fails as the real gate's refusal does; the others go."""
        from arrc_bt.failures import FailureKind
        from arrc_bt.lifecycle import ActionFailed

        view = label.split(" (")[0]
        if view in self.refuse:
            raise ActionFailed(f"refused: {view} leaves the allowed volume", FailureKind.REFUSED)
        self.t += self.move_s
        self.q_now, self._view = np.asarray(q, float), view
        yield

    def observe(self, dwell_s: float = 0.0):
        from types import SimpleNamespace

        self.t += dwell_s
        self.looked_at.append(self._view)
        labels = self.reads.get(self._view) or next(
            (self.reads.get(v, []) for v, q in self.poses if np.allclose(q, self.q_now)), [])   # the same look
        self.poses.append((self._view, self.q_now.copy()))
        for label in labels:
            if label not in self.weak:
                self.last_seen[label] = self.t
        yield
        return [SimpleNamespace(label=label, confidence=0.1 if label in self.weak else 1.0,
                                position_mm=(500.0, -20.0, 70.0)) for label in labels]

    # the world model
    def _estimate(self, label: str, now: float):
        from types import SimpleNamespace

        if label not in self.last_seen:
            return None
        return SimpleNamespace(stale=now - self.last_seen[label] > self.max_age_s, disputed=False, reason=None)

    def fresh(self, label: str):
        est = self._estimate(label, self.t)
        return est if est is not None and not est.stale else None

    def seen(self, label: str | None) -> bool:
        return self.fresh(label) is not None

    # the height map: nothing known stands on the table
    def begin_scan(self) -> None:
        pass

    def height_map(self):
        from types import SimpleNamespace

        return SimpleNamespace(sight_blocked=lambda eye, cells, allow, thin=None: np.zeros(len(cells), dtype=bool),
                               summary=lambda: {}, occupied=lambda: np.zeros((0, 3)))


def _scan_step(plan_steps: list[dict]):
    from arrc_bt.plan import validate as _validate

    plan = _validate({"goal": "g", "steps": plan_steps}, CONFIG)
    return plan, plan.steps[0]


def test_a_view_the_gate_refuses_is_skipped_and_the_next_one_taken():
    """The gate refuses the move to the arc's first view: the step does not fail, the refusal is recorded (an
    event and the coverage record), and the next view is reached and reads the target."""
    from arrc_bt.actions.scan_area import scan_arc

    _plan, step = _scan_step([{"action": "SCAN_AREA", "params": {"target": "screwdriver", "strategy": "arc"}}])
    ex = _FakeCell(refuse={"arc view CENTER"}, reads={"arc view LEFT": ["screwdriver"],
                                                      "arc view RIGHT": ["screwdriver"]})
    for _ in scan_arc(ex, step):
        pass
    (refusal,) = ex.context.events.of_kind("scan_view_refused")
    assert refusal["view"] == "arc view CENTER" and "refused" in refusal["reason"]
    assert len(ex.looked_at) == 1 and ex.looked_at[0] in ("arc view LEFT", "arc view RIGHT")
    (cover,) = ex.context.events.of_kind("scan_coverage")
    assert cover["refused_views"] == ["arc view CENTER"] and cover["looks"] == 1 and cover["missing"] == []


def test_a_target_read_early_that_goes_stale_while_the_scan_looks_for_the_rest_is_looked_at_again():
    """The scan reads the screwdriver at its first view and the tray the plan places it on only at its last,
    by when the screwdriver's estimate is stale: the scan goes back to the view that read it rather than
    failing with the tag read (``family_reach_edge`` seed 201), and searches no further for it."""
    from arrc_bt.actions.scan_area import scan_arc

    _plan, step = _scan_step([
        {"action": "SCAN_AREA", "params": {"target": "screwdriver", "strategy": "arc"}},
        {"action": "APPROACH_OBJECT", "params": {"target": "screwdriver"}},
        {"action": "DESCEND_TO_GRASP", "params": {"target": "screwdriver"}},
        {"action": "CLOSE_GRIPPER", "params": {}},
        {"action": "PLACE_ON", "params": {"target": "tray"}}])
    ex = _FakeCell(refuse=set(), reads={"arc view CENTER": ["screwdriver"], "arc view LEFT": ["tray"],
                                        "arc view RIGHT": ["tray"]}, move_s=11.0)
    ex.state.plans.append(_plan)
    for _ in scan_arc(ex, step):
        pass
    assert ex.looked_at[0] == "arc view CENTER" and ex.seen("screwdriver")
    assert ex.looked_at[-1] == "back to the view that read 'screwdriver'"
    assert not any(v.startswith("search view") for v in ex.looked_at)
    (again,) = ex.context.events.of_kind("scan_look_again")
    assert again["seen"] and ex.context.events.of_kind("scan_coverage")[0]["missing"] == []


def test_a_target_whose_tag_is_read_but_not_taken_fails_saying_so():
    """Every fixed view reads the bottle's tag, each time at a confidence the world model does not fuse (a cap
    tag seen edge-on): the scan fails not found, and says the tag was read, where, and why it was not taken."""
    from arrc_bt.actions.scan_area import scan_arc
    from arrc_bt.lifecycle import ActionFailed

    _plan, step = _scan_step([{"action": "SCAN_AREA", "params": {"target": "bottle", "strategy": "arc"}}])
    ex = _FakeCell(refuse=set(), reads={f"arc view {v}": ["bottle"] for v in ("LEFT", "CENTER", "RIGHT")},
                   weak=frozenset({"bottle"}))
    with pytest.raises(ActionFailed) as err:
        for _ in scan_arc(ex, step):
            pass
    assert "'bottle' not seen by the arc scan" in err.value.reason
    assert "its tag was read at [500, -20, 70] mm but not taken: confidence 0.10 < min_confidence 0.3" \
        in err.value.reason, err.value.reason
    (cover,) = ex.context.events.of_kind("scan_coverage")
    assert cover["missing"] == ["bottle"] and cover["read_not_taken"]["bottle"]["at_mm"] == [500, -20, 70]
