"""Success declared per task and judged from ground truth: every condition, the declaration contract,
derivation from a plan's steps, the task templates, and the judge on PyBullet's settled physics."""

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import jsonschema
import numpy as np
import pytest
import yaml

from arrc_bt import kinematics as kin
from arrc_bt import success as S
from arrc_bt.config import SuccessSettings, load_config, load_dataclass
from arrc_bt.objects import load_objects
from arrc_bt.plan import LABEL_PATTERN, validate

CONFIG = load_config()
LIB = load_objects(CONFIG.objects_file)
TOP = LIB.table.top_z_mm
ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------------ a fake truth


class FakeTruth:
    """The GroundTruth contract on poses and contacts we set by hand."""

    def __init__(self, poses: dict[str, np.ndarray], contacts: dict[str, list[str]] | None = None,
                 specs: dict[str, object] | None = None):
        self.poses, self._contacts = poses, contacts or {}
        self.specs = {k: (specs or {}).get(k, LIB.objects.get(k)) for k in poses}

    def labels(self):
        return list(self.poses)

    def spec(self, label):
        return self.specs[label]

    def object_T(self, label):
        return self.poses[label].copy()

    def contacts(self, label):
        return sorted(self._contacts.get(label, []))

    def tag_world_pose(self, label):
        return self.poses[label] @ self.specs[label].tag_in_object()


def at(x: float, y: float, z: float = TOP, yaw: float = 0.0, roll: float = 0.0) -> np.ndarray:
    return kin.pose((x, y, z), (roll, 0.0, yaw))


def com_at(label: str, x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """The object's pose that puts its centre of mass over (x, y), its resting surface at z."""
    T = at(0.0, 0.0, z, yaw)
    c = T[:3, :3] @ LIB[label].center_of_mass_mm()
    T[0, 3], T[1, 3] = x - c[0], y - c[1]
    return T


def foot_at(label: str, x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """The object's pose that puts the centre of its footprint over (x, y), its resting surface at z."""
    lo, hi = LIB[label].bounds_mm()
    T = at(0.0, 0.0, z, yaw)
    c = T[:3, :3] @ ((lo + hi) / 2.0)
    T[0, 3], T[1, 3] = x - c[0], y - c[1]
    return T


TRAY = at(460.0, -200.0)
BOX = at(410.0, -60.0, yaw=20.0)
BOX_TOP = TOP + 90.0


def inputs(truth, **kw) -> S.JudgeInputs:
    return S.JudgeInputs(truth=truth, objects=LIB, world=kw.pop("world", None), tcp=kw.pop("tcp", None),
                         now=kw.pop("now", 10.0), **kw)


def verdict(item: dict, truth, **kw) -> S.Verdict:
    task = S.judge([item], inputs(truth, **kw))
    assert len(task.verdicts) == 1
    json.dumps(task.to_json())                         # summary.json must be able to hold it
    return task.verdicts[0]


def scene(screwdriver: np.ndarray, contacts: list[str], **more: np.ndarray) -> FakeTruth:
    return FakeTruth({"screwdriver": screwdriver, "tray": TRAY, "box": BOX, **more},
                     {"screwdriver": contacts})


IN_TRAY = {"inside": {"object": "screwdriver", "container": "tray"}}
ON_BOX = {"resting_on": {"object": "screwdriver", "surface": "box"}}

# --------------------------------------------------------------------------------------------- inside


def test_inside_the_tray_with_its_measured_values():
    v = verdict(IN_TRAY, scene(foot_at("screwdriver", 460.0, -200.0, TOP + 6.0), ["tray"]))
    assert v.ok is True and v.name == "inside"
    m = v.measured
    assert m["centre_in_container_mm"] == [-38.4, 0.0]           # the handle is the heavy end
    assert m["centre_margin_mm"] == 85.0                          # 170 mm inner width / 2
    assert m["lowest_mm"] == 6.0 and m["wall_top_mm"] == 35.0 and m["held"] is False
    assert m["footprint_margin_mm"] > 0                           # 230 mm long in a 260 mm tray
    assert v.text().startswith("'screwdriver' inside 'tray': centre of mass 85.0 mm inside the inner edge")


def test_inside_just_outside_the_wall_is_not_inside():
    # centre of mass 2 mm past the inner +x edge (the tray is 260 mm inside along x)
    v = verdict(IN_TRAY, scene(com_at("screwdriver", 460.0 + 132.0, -200.0, TOP + 6.0), ["tray"]))
    assert v.ok is False
    assert v.measured["centre_margin_mm"] == pytest.approx(-2.0, abs=0.05)
    assert v.reason.startswith("centre of mass 2.0 mm outside the inner edge")
    v = verdict(IN_TRAY, scene(com_at("screwdriver", 460.0 + 128.0, -200.0, TOP + 6.0), ["tray"]))
    assert v.ok is True and v.measured["centre_margin_mm"] == pytest.approx(2.0, abs=0.05)


def test_inside_above_the_walls_is_not_inside():
    v = verdict(IN_TRAY, scene(com_at("screwdriver", 460.0, -200.0, TOP + 36.0), ["tray"]))
    assert v.ok is False and v.measured["lowest_mm"] == 36.0
    assert "lowest point 36.0 mm up, walls 35 mm" in v.reason


def test_inside_but_still_held_is_not_inside():
    v = verdict(IN_TRAY, scene(com_at("screwdriver", 460.0, -200.0, TOP + 6.0), ["robot", "tray"]))
    assert v.ok is False and v.measured["held"] is True and v.reason.startswith("held by the robot")


def test_inside_tilted_still_counts_and_reports_the_tilt():
    T = com_at("screwdriver", 460.0, -200.0, TOP + 20.0) @ kin.pose((0, 0, 0), (0.0, 10.0, 0.0))
    v = verdict(IN_TRAY, scene(T, ["tray"]))
    assert v.ok is True and v.measured["tilt_deg"] == 10.0


def test_inside_something_that_is_not_a_container_says_so():
    v = verdict({"inside": {"object": "screwdriver", "container": "box"}}, scene(at(0, 0), []))
    assert v.ok is False and "'box' has no inner volume" in v.reason


# ----------------------------------------------------------------------------------------- resting on


def on_box(dz: float = 0.0, dx: float = 0.0, contacts=("box",), tilt: float = 0.0) -> FakeTruth:
    """The screwdriver lying along the box's 70 mm side, centre of mass ``dx`` along it from the lid centre."""
    c = BOX @ np.array([dx, 0.0, 0.0, 1.0])
    T = com_at("screwdriver", c[0], c[1], BOX_TOP + dz, yaw=20.0)
    if tilt:
        T = T @ kin.pose(LIB["screwdriver"].center_of_mass_mm(), (tilt, 0.0, 0.0)) @ kin.pose(
            -LIB["screwdriver"].center_of_mass_mm(), (0.0, 0.0, 0.0))
    return scene(T, list(contacts))


def test_thresholds_hold_the_raw_measurement_and_only_the_record_is_rounded():
    v = verdict(ON_BOX, on_box(dz=4.96))
    assert v.ok is True and v.measured["lowest_above_top_mm"] == 5.0
    over = verdict(ON_BOX, on_box(dz=5.04))                      # 5.0 once rounded, but above the 5 mm allowed
    assert over.ok is False and over.measured["lowest_above_top_mm"] == 5.0


def test_resting_on_top_of_the_box():
    v = verdict(ON_BOX, on_box(dz=0.8))
    assert v.ok is True
    assert v.condition == "'screwdriver' resting on 'box'"
    assert v.text() == ("'screwdriver' resting on 'box': centre 25.0 mm inside the top face, 0.8 mm above it, "
                        "touching, not held, tilt 0.0°/0.0°")
    m = v.measured
    assert m["centre_in_surface_mm"] == [0.0, 0.0] and m["top_face_mm"] == [70.0, 50.0]
    # the footprint's centre is 38 mm from the centre of mass, beyond the 35 mm half-lid: not the criterion
    assert m["footprint_centre_in_surface_mm"][0] == pytest.approx(38.4, abs=0.1)


def test_resting_on_fails_for_each_reason():
    cases = {
        "lowest point above the lid": (on_box(dz=12.0, contacts=()), "12.0 mm above it (allowed ±5 mm)"),
        "centre past the lid's edge": (on_box(dx=37.0), "centre 2.0 mm outside the top face"),
        "not touching": (on_box(contacts=("table",)), "not touching 'box' (contacts: ['table'])"),
        "still held": (on_box(contacts=("box", "robot")), "held by the robot"),
        "tilted": (on_box(tilt=15.0), "(max 10°)"),
    }
    for why, (truth, text) in cases.items():
        v = verdict(ON_BOX, truth)
        assert v.ok is False, why
        assert text in v.reason, (why, v.reason)
        assert v.text().startswith("'screwdriver' resting on 'box' FAILED: ")


def test_resting_on_the_table_next_to_the_box_is_not_on_the_box():
    truth = scene(com_at("screwdriver", 500.0, 120.0, TOP, yaw=-25.0), ["table"])
    v = verdict(ON_BOX, truth)
    assert v.ok is False and v.measured["lowest_above_top_mm"] == -90.0
    v = verdict({"placed": {"object": "screwdriver", "on": "table"}}, truth)
    assert v.ok is True and v.name == "resting_on" and v.declared == "placed"


def test_thresholds_are_overridable_within_their_bounds():
    truth = on_box(dz=7.0)
    assert verdict(ON_BOX, truth).ok is False
    assert verdict({"resting_on": {**ON_BOX["resting_on"], "gap_mm": 8.0}}, truth).ok is True
    with pytest.raises(ValueError, match="'gap_mm': 50 mm is above the limit 10 mm"):
        verdict({"resting_on": {**ON_BOX["resting_on"], "gap_mm": 50}}, truth)


# ------------------------------------------------------------------------------------------------ placed


def test_placed_is_inside_for_a_container_and_resting_on_otherwise():
    truth = scene(com_at("screwdriver", 460.0, -200.0, TOP + 6.0), ["tray"])
    v = verdict({"placed": {"object": "screwdriver", "on": "tray"}}, truth)
    assert (v.ok, v.name, v.declared, v.condition) == (True, "inside", "placed", "'screwdriver' inside 'tray'")
    v = verdict({"placed": {"object": "screwdriver", "on": "box"}}, on_box())
    assert (v.ok, v.name) == (True, "resting_on")
    v = verdict({"placed": {"object": "screwdriver", "on": "box"}}, truth)
    assert (v.ok, v.name) == (False, "resting_on")


def test_scenes_without_exactly_one_container_are_judged():
    no_tray = FakeTruth({"screwdriver": com_at("screwdriver", 410.0, -60.0, BOX_TOP, 20.0), "box": BOX},
                        {"screwdriver": ["box"]})
    assert verdict({"placed": {"object": "screwdriver", "on": "box"}}, no_tray).ok is True
    assert verdict(IN_TRAY, no_tray).ok is False                  # 'tray' not in this scene: judged, not raised
    assert "'tray' not in this scene" in verdict(IN_TRAY, no_tray).reason
    two = FakeTruth({"screwdriver": com_at("screwdriver", 460.0, 200.0, TOP + 6.0), "tray": TRAY,
                     "bin": at(460.0, 200.0)}, {"screwdriver": ["bin"]}, specs={"bin": LIB["tray"]})
    assert verdict({"placed": {"object": "screwdriver", "on": "bin"}}, two).ok is True
    assert verdict({"placed": {"object": "screwdriver", "on": "tray"}}, two).ok is False


def test_no_ground_truth_is_not_judged_never_guessed():
    for item in (IN_TRAY, ON_BOX, {"placed": {"object": "screwdriver", "on": "tray"}},
                 {"holding": {"object": "box"}}, {"seen": {"objects": ["box"]}},
                 {"hovering": {"object": "box", "height_mm": 100}},
                 {"at_pose": {"object": "box", "xyz_mm": [0, 0, 0]}}, {"released": {}}):
        v = verdict(item, None)
        assert v.ok is None and "no ground truth" in v.reason, item
    task = S.judge([IN_TRAY, {"tcp_at": {"xyz_mm": [300, 0, 350]}}], inputs(None, tcp=at(300, 0, 350)))
    assert task.ok is None and [v.ok for v in task.verdicts] == [None, True]     # the TCP is measured anyway


# ----------------------------------------------------------------------------- the other conditions


def test_at_pose():
    truth = scene(at(500.0, 120.0), [])
    v = verdict({"at_pose": {"object": "screwdriver", "xyz_mm": [503.0, 124.0, TOP]}}, truth)
    assert v.ok is True and v.measured["distance_mm"] == 5.0
    v = verdict({"at_pose": {"object": "screwdriver", "xyz_mm": [503.0, 124.0, TOP], "tolerance_mm": 4.0}}, truth)
    assert v.ok is False and "5.0 mm away (tolerance 4 mm)" in v.reason


@dataclass
class FakeWorld:
    positions: dict[str, tuple[float, float, float]] = field(default_factory=dict)

    def estimate(self, label, now):
        if label not in self.positions:
            return None
        return SimpleNamespace(position=np.asarray(self.positions[label], float), stale=True)


def test_seen_compares_the_estimate_with_the_true_tag():
    truth = FakeTruth({"box": BOX, "tray": TRAY, "cup": at(300, 100)})
    tag = lambda label, d=0.0: tuple(truth.tag_world_pose(label)[:3, 3] + [d, 0.0, 0.0])  # noqa: E731
    world = FakeWorld({"box": tag("box", 0.4), "tray": tag("tray", 3.0)})
    v = verdict({"seen": {"objects": ["box", "tray"]}}, truth, world=world)
    assert v.ok is True and v.measured["objects"]["tray"]["error_mm"] == 3.0
    assert v.reason == "'box' 0.4 mm from its tag, 'tray' 3.0 mm from its tag"
    world.positions["tray"] = tag("tray", 40.0)
    assert "'tray' 40.0 mm from its tag (max 15 mm)" in verdict({"seen": {"objects": ["box", "tray"]}},
                                                                truth, world=world).reason
    assert verdict({"seen": {"objects": ["bottle"]}}, truth, world=world).reason == "'bottle' not in this scene"
    assert verdict({"seen": {"objects": ["cup"]}}, truth, world=world).reason == "'cup' never seen"
    world.positions["cup"] = (300.0, 100.0, 135.0)
    assert verdict({"seen": {"objects": ["cup"]}}, truth, world=FakeWorld(world.positions)).reason == \
        "'cup' has no tag to be seen by"


def hover_point(label: str, height: float, T: np.ndarray) -> np.ndarray:
    return (T @ LIB[label].grasp_in_object())[:3, 3] + [0.0, 0.0, height]


def test_hovering_is_judged_over_the_trace():
    truth = FakeTruth({"box": BOX})
    p = hover_point("box", 100.0, BOX)
    home = at(300.0, 0.0, 350.0)
    item = {"hovering": {"object": "box", "height_mm": 100.0}}
    stay = [(t, home) for t in (0.0, 1.0)] + [(2.0 + 0.02 * i, p + np.array([1.0, 2.0, 0.0])) for i in range(30)] \
        + [(3.0, home)]
    v = verdict(item, truth, tcp=home, tcp_trace=stay)
    assert v.ok is True and v.measured["closest_mm"] == pytest.approx(2.2, abs=0.05)
    assert v.measured["within_s"] == pytest.approx(0.58) and v.measured["from"] == "trace"
    passing = [(0.0, home), (2.0, p + np.array([0.0, 0.0, 5.0])), (2.05, p + np.array([0.0, 0.0, 30.0])), (3.0, home)]
    v = verdict(item, truth, tcp=home, tcp_trace=passing)
    assert v.ok is False and "within it for 0.00 s (needs 0.2 s)" in v.reason
    assert verdict(item, truth, tcp=kin.pose(p, (180, 0, 0))).ok is True          # no trace: the final TCP
    v = verdict(item, truth, tcp=home)
    assert v.ok is False and v.measured["from"] == "final TCP only"
    assert verdict({"hovering": {"object": "box"}}, truth, tcp=home).ok is None   # no height: not judged


def test_hovering_is_judged_over_the_grasp_the_executor_aimed_at():
    """A screwdriver is graspable along its shaft: when the declared point's descent is blocked the executor hovers
    over another, and the judge must measure that hover against the grasp chosen, not the declared one."""
    T = at(450.0, 0.0)
    truth = FakeTruth({"screwdriver": T})
    other = LIB["screwdriver"].grasp_in_object().copy()
    other[0, 3] -= 57.0
    over_other = (T @ other)[:3, 3] + [0.0, 0.0, 100.0]
    item = {"hovering": {"object": "screwdriver", "height_mm": 100.0}}
    trace = [(2.0 + 0.02 * i, over_other) for i in range(30)]
    assert verdict(item, truth, tcp=at(300.0, 0.0, 350.0), tcp_trace=trace).ok is False     # against the declared
    v = verdict(item, truth, tcp=at(300.0, 0.0, 350.0), tcp_trace=trace, aimed={"screwdriver": other})
    assert v.ok is True and v.measured["grasp"] == "aimed" and v.measured["closest_mm"] == 0.0


def test_a_pitched_grasp_is_hovered_over_up_its_own_tool_axis():
    """A grasp pitched 20 deg away from a shelf's plate is approached along the tilted tool axis: the judge measures
    that hover, not one straight above the grasp (about 34 mm off at 100 mm)."""
    T = at(450.0, 0.0)
    truth = FakeTruth({"screwdriver": T})
    c, s = np.cos(np.radians(20.0)), np.sin(np.radians(20.0))
    tilt = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])        # about the jaw axis
    pitched = LIB["screwdriver"].grasp_in_object() @ tilt
    G = T @ pitched
    up_the_axis = G[:3, 3] - 100.0 * G[:3, 2]
    item = {"hovering": {"object": "screwdriver", "height_mm": 100.0}}
    trace = [(2.0 + 0.02 * i, up_the_axis) for i in range(30)]
    v = verdict(item, truth, tcp=at(300.0, 0.0, 350.0), tcp_trace=trace, aimed={"screwdriver": pitched})
    assert v.ok is True and v.measured["closest_mm"] == 0.0
    straight_up = G[:3, 3] + [0.0, 0.0, 100.0]
    trace = [(2.0 + 0.02 * i, straight_up) for i in range(30)]
    assert verdict(item, truth, tcp=at(300.0, 0.0, 350.0), tcp_trace=trace, aimed={"screwdriver": pitched}).ok is False


def test_holding():
    lifted = at(400.0, 0.0, TOP + 100.0)
    truth = FakeTruth({"box": lifted}, {"box": ["robot"]})
    v = verdict({"holding": {"object": "box"}}, truth)
    assert v.ok is True and v.measured["lowest_above_table_mm"] == 100.0
    v = verdict({"holding": {"object": "box"}}, FakeTruth({"box": at(400.0, 0.0)}, {"box": ["robot", "table"]}))
    assert v.ok is False and v.reason.startswith("touching the table; 0.0 mm above the table (min 5 mm)")
    v = verdict({"holding": {"object": "box"}}, FakeTruth({"box": lifted}, {"box": ["tray"]}))
    assert v.ok is False and v.reason.startswith("the robot does not touch it")


def test_released_at_home_and_tcp_at():
    truth = FakeTruth({"box": BOX, "tray": TRAY}, {"box": ["robot", "table"]})
    assert verdict({"released": {}}, truth).reason == "the robot touches ['box']"
    assert verdict({"released": {"object": "tray"}}, truth).ok is True
    home = at(300.0, 0.0, 350.0)
    near = at(300.0, 3.0, 346.0)
    assert verdict({"at_home": {}}, truth, tcp=near, home_tcp=home).measured["distance_mm"] == 5.0
    assert verdict({"at_home": {"tolerance_mm": 4}}, truth, tcp=near, home_tcp=home).ok is False
    assert verdict({"at_home": {}}, truth, tcp=near).ok is None                  # home not given
    assert verdict({"tcp_at": {"xyz_mm": [300, 0, 350]}}, truth, tcp=near).ok is True


def test_task_verdict_combines_and_prints_one_line():
    truth = scene(com_at("screwdriver", 460.0, -200.0, TOP + 6.0), ["tray"])
    good = S.judge([IN_TRAY, {"released": {}}], inputs(truth), source="derived")
    assert good.ok is True
    assert good.text().endswith("; gripper empty: the robot touches nothing (derived from the steps)")
    bad = S.judge([IN_TRAY, ON_BOX, {"hovering": {"object": "box"}}], inputs(truth))
    assert bad.ok is False and [v.ok for v in bad.verdicts] == [True, False, None]
    out = json.loads(json.dumps(bad.to_json()))
    assert out["ok"] is False and out["source"] == "plan" and out["text"] == bad.text()
    assert out["conditions"][1]["measured"]["lowest_above_top_mm"] == -84.0
    assert S.judge([], inputs(truth)).ok is None


# --------------------------------------------------------------------------------- declarations


def test_schema_accepts_good_items_and_rejects_bad_ones():
    schema = S.declaration_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    ok = [{"placed": {"object": "screwdriver", "on": "tray"}}, {"seen": {"objects": ["box", "tray"]}},
          {"at_home": {}}, {"hovering": {"object": "box", "height_mm": 100, "tolerance_mm": 5}}]
    for item in ok:
        jsonschema.validate(item, schema)
        assert S.check_declaration([item]) == []
    bad = [{}, {"placed": {"object": "screwdriver", "on": "tray"}, "seen": {"objects": ["box"]}},
           {"on_top": {"object": "x"}}, {"placed": {"object": "screwdriver"}},
           {"placed": {"object": "Screwdriver", "on": "tray"}}, {"placed": {"object": "$target", "on": "tray"}},
           {"seen": {"objects": []}}, {"at_home": {"tolerance_mm": 99}}, {"tcp_at": {"xyz_mm": [1, 2]}},
           {"inside": {"object": "a", "container": "b", "extra": 1}}]
    for item in bad:
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(item, schema)
        assert S.check_declaration([item]), item


def test_declaration_errors_name_item_condition_argument_and_problem():
    pattern = LABEL_PATTERN
    cases = {
        "not a list": ({"placed": {}}, "success: must be a list of conditions, got dict"),
        "two keys": ([{"a": {}, "b": {}}], "success[0]: a condition is a one-key mapping"),
        "unknown condition": ([{"on_top": {}}], "success[0]: unknown condition 'on_top' (known: inside, "),
        "arguments not a mapping": ([{"placed": ["x"]}], "success[0] 'placed': arguments must be a mapping"),
        "unknown argument": ([{"placed": {"object": "a", "on": "b", "onto": "c"}}],
                             "success[0] 'placed': unknown argument 'onto' (known: object, on, "),
        "missing argument": ([{"at_home": {}}, {"placed": {"object": "a"}}],
                             "success[1] 'placed': missing argument 'on'"),
        "bad label": ([{"holding": {"object": "Box"}}],
                      f"success[0] 'holding' argument 'object': 'Box' is not an object label (a lower-case word "
                      f"matching {pattern})"),
        "role in a plan": ([{"holding": {"object": "$target"}}],
                           "success[0] 'holding' argument 'object': '$target' is a template role"),
        "over the bound": ([{"seen": {"objects": ["box"], "tolerance_mm": 31}}],
                           "success[0] 'seen' argument 'tolerance_mm': 31 mm is above the limit 30 mm"),
        "a bool is no number": ([{"at_home": {"tolerance_mm": True}}],
                                "success[0] 'at_home' argument 'tolerance_mm': must be a number, got True"),
        "bad list entry": ([{"seen": {"objects": ["box", 3]}}],
                           "success[0] 'seen' argument 'objects': [1]: 3 is not an object label"),
        "xyz": ([{"tcp_at": {"xyz_mm": [1, 2, math.inf]}}],
                "success[0] 'tcp_at' argument 'xyz_mm': [2]: must be a number, got inf"),
        "onto itself": ([{"placed": {"object": "box", "on": "box"}}],
                        "success[0] 'placed': the object and 'on' are the same ('box')"),
    }
    for why, (raw, message) in cases.items():
        problems = S.check_declaration(raw)
        assert len(problems) == 1 and problems[0].startswith(message), (why, problems)
    assert S.check_declaration([{"placed": {"object": "$target", "on": "$destination"}}], allow_roles=True) == []
    assert "quote it" in S.check_declaration(yaml.safe_load("[placed: {object: a, on: b}]"))[0]
    assert S.check_declaration([{"holding": {"object": "$thing"}}], allow_roles=True) == [
        "success[0] 'holding' argument 'object': unknown role '$thing' (known: $target, $destination, $held)"]


def test_instantiate_fills_roles_and_drops_what_the_task_cannot_name():
    template = [{"placed": {"object": "$target", "on": "$destination"}}, {"seen": {"objects": ["$target", "tray"]}},
                {"at_home": {}}]
    out = S.instantiate(template, {"target": "screwdriver", "destination": "box"})
    assert out == [{"placed": {"object": "screwdriver", "on": "box"}}, {"seen": {"objects": ["screwdriver", "tray"]}},
                   {"at_home": {}}]
    assert template[0]["placed"]["object"] == "$target"
    assert S.instantiate(template, {"target": None, "destination": "box"}) == [
        {"seen": {"objects": ["tray"]}}, {"at_home": {}}]
    assert S.instantiate([{"seen": {"objects": ["$target"]}}], {}) == []


def front_matter(path: Path) -> dict:
    return yaml.safe_load(path.read_text(encoding="utf-8").split("\n---\n", 1)[0].removeprefix("---\n"))


def test_every_task_template_declares_its_success():
    templates = sorted((ROOT / "knowledge").glob("template-*.md"))
    assert len(templates) >= 8
    declared = {}
    for path in templates:
        fm = front_matter(path)
        assert fm.get("success"), f"{path.name}: no success declaration"
        assert S.check_declaration(fm["success"], allow_roles=True) == [], path.name
        declared[fm["task"]] = [next(iter(item)) for item in fm["success"]]
    assert declared["pick_and_place"] == ["placed"] and declared["place_on"] == ["placed"]
    assert declared["pick"] == ["holding"] and declared["scan"] == ["seen"]
    assert declared["approach"] == ["hovering"] and declared["go_home"] == ["at_home"]
    assert declared["handover"] == ["holding", "at_home"] and declared["release"] == ["released"]


# ------------------------------------------------------------------------------------------- derive


@dataclass(frozen=True)
class FakeAction:
    """The registry's contract: ``success(step, held)``, ``holds(step, held)``, ``moves_arm``."""

    success_fn: object = None
    holds_fn: object = None
    moves_arm: bool = True

    def success(self, step, held):
        return self.success_fn(step, held) if self.success_fn else None

    def holds(self, step, held):
        return self.holds_fn(step, held) if self.holds_fn else held


REGISTRY = {
    "SCAN_AREA": FakeAction(lambda s, h: {"seen": {"objects": [s.target]}} if s.target else None),
    "APPROACH_OBJECT": FakeAction(lambda s, h: {"hovering": {"object": s.target,
                                                             "height_mm": s.params["hover_mm"]}}),
    "DESCEND_TO_GRASP": FakeAction(holds_fn=lambda s, h: s.target),
    "CLOSE_GRIPPER": FakeAction(lambda s, h: {"holding": {"object": h}} if h else None, moves_arm=False),
    "OPEN_GRIPPER": FakeAction(holds_fn=lambda s, h: None, moves_arm=False),
    "RETREAT_Z": FakeAction(),
    "MOVE_TO_POSE": FakeAction(lambda s, h: {"tcp_at": {"xyz_mm": list(s.params["xyz_mm"])}}),
    "PLACE_ON": FakeAction(lambda s, h: {"placed": {"object": h, "on": s.target}} if h else None),
    "GO_HOME": FakeAction(lambda s, h: {"at_home": {}}),
    "WAIT": FakeAction(moves_arm=False),
}


def plan_of(*steps: tuple[str, dict], **extra):
    return validate({"goal": "test", "steps": [{"action": a, "params": p} for a, p in steps], **extra}, CONFIG)


def test_derive_on_the_shipped_example_plans():
    plans = {p.stem: p for p in (ROOT / "examples" / "plans").glob("*.json") if not p.stem.startswith("invalid")}
    assert {"screwdriver_to_tray", "place_bottle_on_tray"} <= set(plans)
    want = {"screwdriver_to_tray": "screwdriver", "place_bottle_on_tray": "bottle"}
    for name, path in plans.items():
        plan = validate(path.read_text(encoding="utf-8"), CONFIG)
        assert S.derive(plan, REGISTRY) == [{"placed": {"object": want[name], "on": "tray"}}, {"at_home": {}}]
        assert S.for_plan(plan, REGISTRY) == (S.derive(plan, REGISTRY), ("derived", "derived"))


def test_derive_a_plan_whose_destination_is_the_box_and_judge_it():
    steps = json.loads((ROOT / "examples/plans/screwdriver_to_tray.json").read_text())["steps"]
    for s in steps:
        if s["action"] == "PLACE_ON":
            s["params"]["target"] = "box"
    plan = validate({"goal": "put the screwdriver on top of the box", "steps": steps}, CONFIG)
    derived = S.derive(plan, REGISTRY)
    assert derived[0] == {"placed": {"object": "screwdriver", "on": "box"}}
    v = S.judge(derived[:1], inputs(on_box(dz=0.5)), "derived")
    assert v.ok is True and v.verdicts[0].name == "resting_on"
    assert v.text().startswith("'screwdriver' resting on 'box': centre 25.0 mm inside the top face, 0.5 mm above")


def test_derive_keeps_the_last_condition_per_object_and_what_still_holds():
    pick = plan_of(("SCAN_AREA", {"target": "box"}), ("APPROACH_OBJECT", {"target": "box"}),
                   ("DESCEND_TO_GRASP", {"target": "box"}), ("CLOSE_GRIPPER", {}), ("RETREAT_Z", {}))
    assert S.derive(pick, REGISTRY) == [{"holding": {"object": "box"}}]
    dropped = plan_of(*[(s.action, dict(s.params)) for s in pick.steps], ("OPEN_GRIPPER", {}))
    # let go with no place: it must come to rest on a support (issue 16: a dropped object is never a success)
    assert S.derive(dropped, REGISTRY) == [{"released": {"object": "box"}}]
    scan = plan_of(("SCAN_AREA", {"target": "box"}), ("SCAN_AREA", {"target": "tray"}), ("GO_HOME", {}))
    assert S.derive(scan, REGISTRY) == [{"seen": {"objects": ["box", "tray"]}}, {"at_home": {}}]
    moved = plan_of(("MOVE_TO_POSE", {"xyz_mm": [400, 0, 300]}), ("WAIT", {"duration_sec": 1}))
    assert S.derive(moved, REGISTRY) == [{"tcp_at": {"xyz_mm": [400.0, 0.0, 300.0]}}]
    undone = plan_of(("MOVE_TO_POSE", {"xyz_mm": [400, 0, 300]}), ("RETREAT_Z", {"distance_mm": 50}))
    assert S.derive(undone, REGISTRY) == []


def test_derive_rejects_an_unknown_action_or_a_malformed_hook():
    plan = plan_of(("GO_HOME", {}))
    with pytest.raises(ValueError, match="step 1: action 'GO_HOME' is not in the registry"):
        S.derive(plan, {})
    broken = {"GO_HOME": FakeAction(lambda s, h: {"at_home": {"tolerance_mm": 1000}})}
    with pytest.raises(ValueError, match=r"(?s)step 1 GO_HOME: its success hook.*above the limit 20 mm"):
        S.derive(plan, broken)


def test_for_plan_resolves_the_hover_height_and_adds_what_the_steps_establish():
    plan = plan_of(("SCAN_AREA", {"target": "box"}), ("APPROACH_OBJECT", {"target": "box", "hover_mm": 120}),
                   ("GO_HOME", {}))
    declared = SimpleNamespace(steps=plan.steps, success=({"hovering": {"object": "box"}},))
    assert S.for_plan(declared, REGISTRY) == ([{"hovering": {"object": "box", "height_mm": 120.0}}, {"at_home": {}}],
                                              ("plan", "derived"))
    assert S.for_plan(plan, REGISTRY)[1] == ("derived", "derived")
    # the hover before a grasp is found though the place that follows is what the steps establish last
    example = validate((ROOT / "examples/plans/screwdriver_to_tray.json").read_text(), CONFIG)
    declared = SimpleNamespace(steps=example.steps, success=({"hovering": {"object": "screwdriver"}},))
    assert S.for_plan(declared, REGISTRY)[0] == [{"hovering": {"object": "screwdriver", "height_mm": 100.0}},
                                                 PLACED, {"at_home": {}}]


def test_derive_with_the_real_registry():
    plan = validate((ROOT / "examples/plans/screwdriver_to_tray.json").read_text(), CONFIG)
    derived = S.derive(plan)
    assert {"placed": {"object": "screwdriver", "on": "tray"}} in derived
    assert S.check_declaration(derived) == []


# ------------------------------------------------------------------- a plan's declaration and its steps


def example_plan(**extra):
    """The shipped pick-and-place plan (screwdriver into the tray, then home), with extra top-level keys."""
    doc = json.loads((ROOT / "examples/plans/screwdriver_to_tray.json").read_text())
    return validate({**doc, **extra}, CONFIG)


HOME = at(300.0, 0.0, 350.0)
PLACED = {"placed": {"object": "screwdriver", "on": "tray"}}


@pytest.mark.parametrize("declared", [{"released": {}}, {"at_home": {}}])
def test_a_plan_cannot_grade_itself_by_declaring_less_than_its_steps(declared):
    # a model's plan for "place it on the tray" that declares only what holds anyway
    plan = example_plan(success=[declared])
    declarations, origins = S.for_plan(plan, REGISTRY)
    assert declarations[0] == declared and PLACED in declarations
    on_table = scene(com_at("screwdriver", 520.0, 140.0, TOP, yaw=-25.0), ["table"])
    task = S.judge(declarations, inputs(on_table, tcp=HOME, home_tcp=HOME), origins)
    assert task.ok is False and task.source in ("plan+derived", "plan")
    placed = next(v for v in task.verdicts if v.declared == "placed")
    assert placed.ok is False and placed.origin == "derived"
    assert "'screwdriver' inside 'tray' (from the steps) FAILED: " in task.text()
    assert task.to_json()["conditions"][declarations.index(PLACED)]["from"] == "derived"
    in_tray = scene(foot_at("screwdriver", 460.0, -200.0, TOP + 6.0), ["tray"])
    assert S.judge(declarations, inputs(in_tray, tcp=HOME, home_tcp=HOME), origins).ok is True


def test_released_declared_is_judged_with_the_place_and_the_home_its_steps_establish():
    declarations, origins = S.for_plan(example_plan(success=[{"released": {}}]), REGISTRY)
    assert declarations == [{"released": {}}, PLACED, {"at_home": {}}]
    assert origins == ("plan", "derived", "derived")
    in_tray = scene(foot_at("screwdriver", 460.0, -200.0, TOP + 6.0), ["tray"])
    task = S.judge(declarations, inputs(in_tray, tcp=HOME, home_tcp=HOME), origins)
    assert (task.ok, task.source) == (True, "plan+derived")
    assert task.text().startswith("gripper empty: the robot touches nothing; 'screwdriver' inside 'tray' "
                                  "(from the steps): centre of mass 85.0 mm inside")
    assert task.text().endswith("; arm at home (from the steps): TCP 0.0 mm away (tolerance 10 mm)")


def test_a_template_declaration_that_matches_the_steps_is_judged_once():
    # the pick-and-place template declares the place; the steps add only the return home
    declarations, origins = S.for_plan(example_plan(success=[PLACED]), REGISTRY)
    assert (declarations, origins) == ([PLACED, {"at_home": {}}], ("plan", "derived"))
    everything = example_plan(success=[{"at_home": {}}, PLACED])
    assert S.for_plan(everything, REGISTRY) == ([{"at_home": {}}, PLACED], ("plan", "plan"))
    in_tray = scene(foot_at("screwdriver", 460.0, -200.0, TOP + 6.0), ["tray"])
    task = S.judge(*S.for_plan(everything, REGISTRY)[:1], inputs(in_tray, tcp=HOME, home_tcp=HOME),
                   S.for_plan(everything, REGISTRY)[1])
    assert len(task.verdicts) == 2 and task.source == "plan" and "from the steps" not in task.text()
    # the same condition about another place is another condition: both are judged
    elsewhere = S.for_plan(example_plan(success=[{"placed": {"object": "screwdriver", "on": "box"}}]), REGISTRY)
    assert elsewhere[0] == [{"placed": {"object": "screwdriver", "on": "box"}}, PLACED, {"at_home": {}}]


def test_a_declaration_tightens_what_its_steps_establish_and_never_loosens_it():
    loose = {"placed": {"object": "screwdriver", "on": "tray", "gap_mm": 10, "margin_mm": 5, "max_tilt_deg": 2}}
    declarations, _ = S.for_plan(example_plan(success=[loose]), REGISTRY)
    # the gap back to the default 5 mm; the stricter margin and tilt kept
    assert declarations[0] == {"placed": {"object": "screwdriver", "on": "tray", "gap_mm": 5.0, "margin_mm": 5,
                                          "max_tilt_deg": 2}}
    tight = dict(REGISTRY, APPROACH_OBJECT=FakeAction(lambda s, h: {"hovering": {
        "object": s.target, "height_mm": s.params["hover_mm"], "tolerance_mm": 8.0}}))
    plan = plan_of(("SCAN_AREA", {"target": "box"}), ("APPROACH_OBJECT", {"target": "box", "hover_mm": 120}),
                   ("RETREAT_Z", {}))
    for asked, judged in ((20.0, 8.0), (4.0, 4.0)):
        hover = SimpleNamespace(steps=plan.steps, success=(
            {"hovering": {"object": "box", "tolerance_mm": asked, "dwell_s": 0.0}},))
        assert S.for_plan(hover, tight) == ([{"hovering": {"object": "box", "tolerance_mm": judged, "dwell_s": 0.2,
                                                           "height_mm": 120.0}}], ("plan",))


def test_a_declared_seen_covers_its_objects_and_the_steps_add_the_others():
    plan = plan_of(("SCAN_AREA", {"target": "box"}), ("SCAN_AREA", {"target": "tray"}), ("GO_HOME", {}))
    declared = SimpleNamespace(steps=plan.steps, success=({"seen": {"objects": ["box"], "tolerance_mm": 30}},))
    assert S.for_plan(declared, REGISTRY) == (
        [{"seen": {"objects": ["box"], "tolerance_mm": 15.0}}, {"seen": {"objects": ["tray"]}}, {"at_home": {}}],
        ("plan", "derived", "derived"))


def test_judge_needs_one_origin_per_condition():
    truth = scene(com_at("screwdriver", 460.0, -200.0, TOP + 6.0), ["tray"])
    with pytest.raises(ValueError, match="source must be 'plan' or 'derived', or one of them per condition"):
        S.judge([IN_TRAY], inputs(truth), ("plan", "derived"))
    with pytest.raises(ValueError, match="got 'model'"):
        S.judge([IN_TRAY], inputs(truth), "model")


# ------------------------------------------------------------------------------ thresholds are data


def settings_with(tmp_path: Path, change) -> SuccessSettings:
    """``config/success.yaml`` changed by ``change(data)``, loaded strictly."""
    data = yaml.safe_load((CONFIG.root / "success.yaml").read_text())
    change(data)
    path = tmp_path / "success.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_dataclass(SuccessSettings, path)


def test_every_threshold_of_the_vocabulary_is_in_the_config_and_the_judge_defaults_to_it():
    for name, args in S.ARGS.items():
        numbers = {a for a, arg in args.items() if arg.kind == "number"}
        assert set(S.thresholds(name, CONFIG.success)) == numbers, name
        assert all(args[a].stricter in ("lower", "higher") for a in numbers if a != "height_mm"), name
    assert S.thresholds("placed")["gap_mm"] == CONFIG.success.resting_on.gap_mm
    truth = on_box(dz=7.0)
    assert verdict(ON_BOX, truth).ok is False
    assert verdict(ON_BOX, truth, settings=CONFIG.success).ok is False


def test_the_judge_takes_its_defaults_and_ranges_from_the_settings(tmp_path: Path):
    strict = settings_with(tmp_path, lambda d: d["at_home"].update(tolerance_mm={"default": 3, "min": 0.5,
                                                                                   "max": 4}))
    truth = FakeTruth({"box": BOX})
    near = at(300.0, 3.0, 346.0)                                                  # 5 mm from home
    assert verdict({"at_home": {}}, truth, tcp=near, home_tcp=HOME).ok is True
    v = verdict({"at_home": {}}, truth, tcp=near, home_tcp=HOME, settings=strict)
    assert v.ok is False and v.reason == "TCP 5.0 mm away (tolerance 3 mm)"
    problem = "success[0] 'at_home' argument 'tolerance_mm': 10 mm is above the limit 4 mm"
    assert S.check_declaration([{"at_home": {"tolerance_mm": 10}}], settings=strict) == [problem]
    assert S.check_declaration([{"at_home": {"tolerance_mm": 10}}]) == []
    with pytest.raises(ValueError, match="above the limit 4 mm"):
        S.judge([{"at_home": {"tolerance_mm": 10}}], inputs(truth, tcp=near, home_tcp=HOME, settings=strict))
    tol = S.declaration_schema(strict)["properties"]["at_home"]["properties"]["tolerance_mm"]
    assert (tol["minimum"], tol["maximum"], tol["default"]) == (0.5, 4.0, 3.0)
    assert S.declaration_schema()["properties"]["at_home"]["properties"]["tolerance_mm"]["maximum"] == 20.0


def test_placed_is_judged_with_the_thresholds_of_what_it_is_judged_as(tmp_path: Path):
    deep = settings_with(tmp_path, lambda d: d["inside"].update(margin_mm={"default": 90, "min": 0, "max": 100}))
    in_tray = scene(com_at("screwdriver", 460.0, -200.0, TOP + 6.0), ["tray"])
    v = verdict(PLACED, in_tray, settings=deep)
    assert v.ok is False and "(needs 90 mm inside)" in v.reason and v.measured["limits"] == {"margin_mm": 90.0}
    assert verdict({"placed": {"object": "screwdriver", "on": "box"}}, on_box(), settings=deep).ok is True
    assert S.thresholds("placed", deep)["margin_mm"].max == 50.0          # within both ranges
    # a margin the inside default demands is kept by for_plan against a looser declared one
    assert S.for_plan(example_plan(success=[{"placed": {"object": "screwdriver", "on": "tray", "margin_mm": 0}}]),
                      REGISTRY, deep)[0][0]["placed"]["margin_mm"] == 90.0


# --------------------------------------------------------------------------------------------- PyBullet


@pytest.fixture(scope="module")
def sim_cell():
    from arrc_bt.sim.cell import make_sim_cell

    cell = make_sim_cell(CONFIG, scene="default", renderer="tiny", with_robot=False)
    cell.advance(0.5)
    yield cell
    cell.close()


def quaternion(R: np.ndarray) -> list[float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method)."""
    t = np.trace(R)
    if t > 0:
        w = math.sqrt(1.0 + t) / 2.0
        return [(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w), w]
    i = int(np.argmax(np.diag(R)))
    j, k = (i + 1) % 3, (i + 2) % 3
    r = math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
    q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / (2 * r)]
    q[i], q[j], q[k] = r / 2.0, (R[j, i] + R[i, j]) / (2 * r), (R[k, i] + R[i, k]) / (2 * r)
    return q


def put(cell, label: str, T_world_object: np.ndarray, settle_s: float = 1.0) -> None:
    """Move ``label`` so its object frame is at ``T_world_object`` (a hair up), and let physics settle it."""
    import pybullet as pb

    gt = cell.ground_truth
    body = gt.body_id(label)
    client = cell.handles.client
    pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=client)
    T_body = np.eye(4)
    T_body[:3, :3] = np.asarray(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
    T_body[:3, 3] = np.asarray(pos) * 1000.0
    T_obj_body = np.linalg.inv(gt.object_T(label)) @ T_body
    T = T_world_object.copy()
    T[2, 3] += 1.0
    T_new = T @ T_obj_body
    pb.resetBasePositionAndOrientation(body, (T_new[:3, 3] / 1000.0).tolist(), quaternion(T_new[:3, :3]),
                                       physicsClientId=client)
    pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=client)
    cell.advance(settle_s)


def sim_verdicts(cell, *items: dict) -> list[S.Verdict]:
    ins = S.JudgeInputs(truth=cell.ground_truth, objects=LIB, world=None, tcp=None, now=0.0)
    return list(S.judge(list(items), ins).verdicts)


@pytest.mark.sim
def test_pybullet_screwdriver_in_the_tray_on_the_box_and_on_the_table(sim_cell):
    gt = sim_cell.ground_truth
    tray, box = gt.object_T("tray"), gt.object_T("box")
    in_tray = {"placed": {"object": "screwdriver", "on": "tray"}}
    on_box_ = {"placed": {"object": "screwdriver", "on": "box"}}
    on_table = {"placed": {"object": "screwdriver", "on": "table"}}

    c = tray[:3, 3]
    put(sim_cell, "screwdriver", foot_at("screwdriver", c[0], c[1], c[2] + 6.0, yaw=0.0))
    inside, top, table = sim_verdicts(sim_cell, in_tray, on_box_, on_table)
    assert inside.ok is True and inside.name == "inside", inside.text()
    assert inside.measured["lowest_mm"] == pytest.approx(6.0, abs=1.0)
    assert inside.measured["centre_in_container_mm"][0] == pytest.approx(-38.4, abs=3.0)
    assert inside.measured["footprint_margin_mm"] > 5.0 and "tray" in inside.measured["contacts"]
    assert top.ok is False and table.ok is False

    lid = box @ np.array([0.0, 0.0, 90.0, 1.0])
    yaw = math.degrees(math.atan2(box[1, 0], box[0, 0]))
    put(sim_cell, "screwdriver", com_at("screwdriver", lid[0], lid[1], lid[2], yaw=yaw))
    inside, top, table = sim_verdicts(sim_cell, in_tray, on_box_, on_table)
    assert top.ok is True and top.name == "resting_on", top.text()
    assert abs(top.measured["lowest_above_top_mm"]) < 2.0 and top.measured["touching"] is True
    assert top.measured["tilt_deg"] < 3.0 and top.measured["centre_margin_mm"] > 20.0
    assert inside.ok is False and "outside the inner edge" in inside.reason
    assert table.ok is False

    # centred by its footprint instead, the handle's weight tips it off the lid: judged from where it lies
    put(sim_cell, "screwdriver", foot_at("screwdriver", lid[0], lid[1], lid[2], yaw=yaw), settle_s=2.0)
    top, = sim_verdicts(sim_cell, on_box_)
    assert top.ok is False and top.measured["touching"] is False, top.text()
    assert top.measured["lowest_above_top_mm"] < -50.0

    put(sim_cell, "screwdriver", com_at("screwdriver", 520.0, 140.0, TOP, yaw=-25.0))
    inside, top, table = sim_verdicts(sim_cell, in_tray, on_box_, on_table)
    assert table.ok is True and table.measured["touching"] is True, table.text()
    assert inside.ok is False and top.ok is False
    assert top.measured["lowest_above_top_mm"] == pytest.approx(-90.0, abs=2.0) and not top.measured["touching"]
