"""The action registry: definitions checked on load, every action run on scripted ports and in the twin, and a
toy action added from a file outside the package (validated, compiled, rendered, executed).

The sweep covers whatever is registered, so a new action is tested here without a new test: its parameters
are drawn from its own declaration (labels name the scene's objects, numbers take their default or a value
10 % up their configured range) and it runs after the first of a few standard preludes it succeeds after.
"""

from __future__ import annotations

import re
import shutil
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt import success
from arrc_bt.actions import (
    REGISTRY,
    ActionDef,
    Param,
    Registry,
    RegistryError,
    catalogue_text,
    common,
    prepare,
    resolve,
)
from arrc_bt.actions.place_on import place_pose
from arrc_bt.actions.registry import COMMON, hook_doc
from arrc_bt.compiler import Compiler
from arrc_bt.config import ConfigError, load_config
from arrc_bt.context import TaskContext
from arrc_bt.executor import CellExecutor
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed, Progress
from arrc_bt.objects import load_objects
from arrc_bt.plan import ACTIONS, PlanError, Step, plan_schema, validate
from arrc_bt.prompt import actions_text, constraints_text
from arrc_bt.render import review_text
from arrc_bt.runner import Runner
from arrc_bt.scripted import ScriptedPerception, scripted_cell
from executors import executor_on

CFG = load_config()
TARGET, DEST = "screwdriver", "tray"

#: Standard preludes, tried in order: the state an action may need (something seen, the arm hovering over the
#: target, the target held). ``$label`` is what an action's label parameters name after the prelude.
PRELUDES: dict[str, tuple[list[dict[str, Any]], str]] = {
    "observed": ([{"action": "OPEN_GRIPPER", "params": {}},
                  {"action": "SCAN_AREA", "params": {"target": TARGET}}], TARGET),
    "hovering": ([{"action": "OPEN_GRIPPER", "params": {}},
                  {"action": "SCAN_AREA", "params": {"target": TARGET}},
                  {"action": "APPROACH_OBJECT", "params": {"target": TARGET}}], TARGET),
    "holding": ([{"action": "OPEN_GRIPPER", "params": {}},
                 {"action": "SCAN_AREA", "params": {"target": TARGET}},
                 {"action": "APPROACH_OBJECT", "params": {"target": TARGET}},
                 {"action": "DESCEND_TO_GRASP", "params": {"target": TARGET}},
                 {"action": "CLOSE_GRIPPER", "params": {}},
                 {"action": "RETREAT_Z", "params": {}}], DEST),
}


def params_for(defn: ActionDef, label: str) -> dict[str, Any]:
    """Parameters for a run of ``defn`` drawn from its declaration alone."""
    out: dict[str, Any] = {"retries": 0}
    home = np.radians(CFG.robot.poses.home_joints_deg)
    for name, p in defn.params.items():
        if name in COMMON:
            continue
        if p.kind == "label":
            out[name] = label
        elif p.has_default():
            continue
        elif p.kind in ("number", "integer"):
            lo, hi = p.bound(CFG)
            out[name] = lo + (hi - lo) * 0.1 if p.kind == "number" else int(lo)
        elif p.kind == "xyz":
            out[name] = [round(float(v), 1) for v in kin.fk(home, CFG.gripper.tcp_offset_mm)[:3, 3]]
        elif p.kind == "enum":
            out[name] = p.choices[0]
    return out


def run_plan(cell: Any, perception: Any, steps: list[dict[str, Any]], cfg: Any = CFG, max_s: float = 240.0,
             tcp_trace: list[tuple[float, np.ndarray]] | None = None):
    """Validate, compile and tick ``steps`` on ``cell`` with the real executor; (status, context, task).

    ``tcp_trace`` collects ``(t, TCP xyz)`` after every tick (what the success judge reads for ``hovering``).
    """
    executor = executor_on(cell, cfg, perception=perception)
    context = executor.context
    plan = validate({"goal": "registry sweep", "steps": steps}, cfg)
    task = Compiler(cfg, executor, context, executor).compile(plan, None, 0)
    period = cfg.robot.control.period_s
    observers = [] if tcp_trace is None else [lambda _runner: tcp_trace.append((cell.clock.now(), tcp_of(cell)[:3, 3]))]
    result = Runner(task, cell.advance, period, observers=observers).run(max_ticks=int(max_s / period))
    return result.status, context, task


def tcp_of(cell: Any, cfg: Any = CFG) -> np.ndarray:
    return kin.fk(np.asarray(cell.arm.joint_positions(), dtype=float), cfg.gripper.tcp_offset_mm)


def scripted_executor(cfg: Any = CFG) -> tuple[CellExecutor, Any]:
    """The real executor on a fresh scripted cell; (executor, cell)."""
    cell, scene = scripted_cell(cfg)
    return executor_on(cell, cfg, perception=ScriptedPerception(scene)), cell


def drive(ex: CellExecutor, kind: str, step: Step | None, max_s: float = 120.0) -> tuple[Progress, Any]:
    """Run one action through the executor as a leaf would, to its end (or ``max_s``); (last progress, action)."""
    action = ex(kind, step)
    action.start(ex.now())
    for _ in range(int(max_s / ex.period)):
        progress = action.step(ex.now())
        if progress != Progress.RUNNING:
            break
        ex.cell.advance(ex.period)
    return progress, action


_BUG = re.compile(r"^[A-Z]\w*(Error|Exception): ")


def _bug(context: TaskContext) -> list[str]:
    """Failures that are an exception escaping a script (the leaf reports ``Type: message``), not ActionFailed."""
    return [f.reason for f in context.failures if _BUG.match(f.reason)]


def sweep(defn: ActionDef, on_scripted: bool = True) -> Iterator[tuple[str, str, TaskContext]]:
    """Run ``defn`` after each prelude in turn on scripted ports; yields (prelude, status, context)."""
    for name, (prelude, label) in PRELUDES.items():
        cell, scene = scripted_cell(CFG)
        step = {"action": defn.name, "params": params_for(defn, label)}
        status, context, _ = run_plan(cell, ScriptedPerception(scene), [*prelude, step])
        yield name, status, context
        if status == "SUCCESS":
            return


_SCRIPTED_PRELUDE: dict[str, str] = {}


def scripted_prelude(name: str) -> str:
    """The first prelude after which action ``name`` succeeds on scripted ports (cached for the twin test)."""
    if name not in _SCRIPTED_PRELUDE:
        runs = list(sweep(REGISTRY[name]))
        for prelude, _status, context in runs:
            assert not _bug(context), f"{name} after {prelude}: {_bug(context)}"
        last = runs[-1]
        assert last[1] == "SUCCESS", (f"{name} succeeds after none of the preludes; last failures: "
                                      f"{[str(f) for f in last[2].failures]}")
        _SCRIPTED_PRELUDE[name] = last[0]
    return _SCRIPTED_PRELUDE[name]


# ------------------------------------------------------------------------------------- the registry-wide sweep


@pytest.mark.parametrize("name", list(ACTIONS))
def test_every_plan_action_succeeds_on_scripted_ports(name):
    scripted_prelude(name)                  # asserts that one prelude leads to success, and no script crashed


@pytest.mark.parametrize("kind", [n for n, d in REGISTRY.items() if not d.in_plan])
def test_every_compiler_kind_runs_on_scripted_ports(kind):
    """The scan variants and the emergency retreat, driven directly through the executor as the compiler would."""
    ex, cell = scripted_executor()
    step = _step("SCAN_AREA", target=TARGET) if REGISTRY[kind].params else None
    if kind == "EMERGENCY_RETREAT":          # from somewhere low, so the retreat has to move
        low = kin.down_pose((400.0, 0.0, 120.0), 0.0)
        cell.arm.q = kin.ik(low, cell.arm.q, ex.offset).q
    progress, action = drive(ex, kind, step)
    assert progress == Progress.SUCCESS, action.reason
    if kind == "EMERGENCY_RETREAT":
        assert ex.tcp()[2, 3] >= CFG.robot.poses.safe_height_mm - 1.0
    else:
        assert ex.seen(TARGET)


def release_after(steps: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """An OPEN_GRIPPER to append when the last step's condition is about the object still in hand (a placement:
    judged once the hand lets go, as the OPEN_GRIPPER after it in any plan does), else nothing."""
    held, cond = None, None
    for step in validate({"goal": "g", "steps": steps}, CFG).steps:
        defn = REGISTRY[step.action]
        cond, held = defn.success(step, held), defn.holds(step, held)
    if held and cond and "holding" not in cond and held in next(iter(cond.values())).values():
        return [{"action": "OPEN_GRIPPER", "params": {}}]
    return []


def judge_run(cell: Any, context: TaskContext, tcp_trace: list[tuple[float, np.ndarray]]) -> success.TaskVerdict:
    """The run's derived (or declared) success condition, judged against the twin's ground truth."""
    decl, src = success.for_plan(context.state.plans[0])
    inputs = success.JudgeInputs(
        truth=cell.ground_truth, objects=load_objects(CFG.objects_file), world=context.world, tcp=tcp_of(cell),
        now=cell.clock.now(), tcp_trace=tuple(tcp_trace),
        home_tcp=kin.fk(np.radians(CFG.robot.poses.home_joints_deg), CFG.gripper.tcp_offset_mm))
    return success.judge(decl, inputs, src)


@pytest.mark.sim
@pytest.mark.parametrize("name", list(ACTIONS))
def test_every_plan_action_succeeds_in_the_twin(name):
    """Every action runs in PyBullet, and what its plan says it established holds by ground truth."""
    from arrc_bt.backends import make_cell
    from arrc_bt.perception import TagPerception

    prelude, label = PRELUDES[scripted_prelude(name)]
    steps = [*prelude, {"action": name, "params": params_for(REGISTRY[name], label)}]
    steps += release_after(steps)
    trace: list[tuple[float, np.ndarray]] = []
    with make_cell(CFG) as cell:
        status, context, _ = run_plan(cell, TagPerception.from_config(CFG), steps, tcp_trace=trace)
        assert status == "SUCCESS", [str(f) for f in context.failures]
        verdict = judge_run(cell, context, trace)
    judged = [v for v in verdict.verdicts if v.ok is not None]
    assert judged, f"{name}: the twin judged none of {[v.text() for v in verdict.verdicts]}"
    assert all(v.ok for v in judged), "\n".join(v.text() for v in verdict.verdicts)


def test_hooks_walk_a_pick_and_place():
    plan = validate(json_plan(), CFG)
    held, established = None, []
    for step in plan.steps:
        defn = REGISTRY[step.action]
        cond = defn.success(step, held)
        held = defn.holds(step, held)
        if cond:
            established.append(next(iter(cond)))
    assert held is None                                   # opened at the end
    assert "placed" in established and established.index("seen") < established.index("placed")
    place = next(s for s in plan.steps if s.action == "PLACE_ON")
    assert REGISTRY["PLACE_ON"].success(place, TARGET) == {"placed": {"object": TARGET, "on": DEST}}


def json_plan() -> dict[str, Any]:
    steps = [*PRELUDES["holding"][0], {"action": "PLACE_ON", "params": {"target": DEST}},
             {"action": "OPEN_GRIPPER", "params": {}}, {"action": "GO_HOME", "params": {}}]
    return {"goal": "pick and place", "steps": steps}


# ----------------------------------------------------------------------------------------- load-time checks


def _toy(name: str = "TOY", **kw: Any) -> ActionDef:
    def script(ex: Any, step: Any) -> Iterator[None]:
        yield

    params = kw.pop("params", common(height_mm=Param("number", "how far", "mm", "plan_bounds.retreat_mm",
                                                     required=True)))
    return ActionDef(name, "a toy", params, kw.pop("script", script), **kw)


def test_a_duplicate_name_is_refused_naming_both_places():
    reg = Registry()
    reg.add(_toy(), "first.py")
    with pytest.raises(RegistryError, match=r"duplicate action 'TOY': defined in first.py and in second.py"):
        reg.add(_toy(), "second.py")


def test_an_action_without_a_script_is_refused():
    with pytest.raises(RegistryError, match=r"action 'TOY' \(toy.py\): has no script"):
        Registry().add(_toy(script=None), "toy.py")


def test_an_action_with_variants_needs_no_script_and_the_executor_will_not_run_it_whole():
    assert REGISTRY["SCAN_AREA"].script is None and REGISTRY["SCAN_AREA"].variants is not None
    ex, _ = scripted_executor()
    with pytest.raises(KeyError, match=r"'SCAN_AREA' has no script of its own: compile its step"):
        ex("SCAN_AREA", _step("SCAN_AREA", target=TARGET))


def test_problems_in_several_config_files_are_raised_for_the_first_file_only():
    reg = Registry()
    reg.add(_toy(params=common(near=Param("number", "how far", "mm", "plan_bounds.nudge_mm"),
                               squeeze=Param("number", "how hard", "mm", "gripper.nudge_mm"))), "toy.py")
    with pytest.raises(ConfigError) as err:
        reg.check(CFG)
    assert err.value.file.endswith("robot.yaml")
    assert [key for key, _ in err.value.problems] == ["plan_bounds.nudge_mm"]


def test_a_parameter_without_doc_or_unit_or_bound_is_refused():
    bad = common(height_mm=Param("number", "", ""))
    with pytest.raises(RegistryError) as err:
        Registry().add(_toy(params=bad), "toy.py")
    msg = str(err.value)
    assert "parameter 'height_mm' has no doc" in msg and "has no unit" in msg and "has no bound_key" in msg


def test_a_bound_key_missing_from_config_names_action_parameter_and_key():
    reg = Registry()
    reg.add(_toy(params=common(height_mm=Param("number", "how far", "mm", "plan_bounds.nudge_mm"))), "toy.py")
    with pytest.raises(ConfigError) as err:
        reg.check(CFG)
    msg = str(err.value)
    assert "robot.yaml" in msg and "plan_bounds.nudge_mm" in msg and "action TOY, parameter height_mm" in msg


def test_a_default_outside_its_bound_is_a_config_error():
    reg = Registry()
    reg.add(_toy(params=common(height_mm=Param("number", "how far", "mm", "plan_bounds.retreat_mm",
                                               default_key="defaults.speed_mm_s", limit="limits.max_single_move_mm"))))
    assert reg.check(CFG) is None                       # 100 is inside retreat_mm 10..300
    reg = Registry()
    reg.add(_toy(params=common(height_mm=Param("number", "how far", "mm", "plan_bounds.hover_mm", default=500.0))))
    with pytest.raises(ConfigError, match=r"the default 500 is outside the bound 40..250"):
        reg.check(CFG)


def test_a_module_without_action_is_refused(tmp_path):
    path = tmp_path / "empty_action.py"
    path.write_text("X = 1\n")
    with pytest.raises(RegistryError, match="defines no ACTION"):
        Registry().register_module(path)


def test_catalogue_lists_units_ranges_keys_and_defaults():
    text = catalogue_text(CFG)
    assert "WAIT  (does not move the arm)" in text
    assert "duration_sec: how long to wait [number, s, range 0..30 (plan_bounds.wait_sec), required]" in text
    assert "speed_mm_s: TCP speed along the path [number, mm/s, range 5..150 " \
           "(plan_bounds.min_speed_mm_s .. limits.max_tcp_speed_mm_s), default 100 (defaults.speed_mm_s)]" in text
    assert "SCAN_ARC" not in text and "EMERGENCY_RETREAT" not in text


def test_a_hook_without_a_docstring_is_refused():
    with pytest.raises(RegistryError, match=r"its success hook '<lambda>' has no docstring"):
        Registry().add(_toy(success=lambda step, held: None), "toy.py")


def test_catalogue_shows_each_actions_risk_check_and_success_condition():
    blocks = {b.split("\n", 1)[0].split()[0]: b.splitlines() for b in catalogue_text(CFG).strip().split("\n\n")}
    assert set(blocks) == set(ACTIONS)
    for name, lines in blocks.items():
        defn = REGISTRY[name]
        assert lines[-2].startswith("  risk: ") and lines[-1] == f"  success: {hook_doc(defn.success)}", name
    assert blocks["PLACE_ON"][-2:] == ["  risk: speed_mm_s over 80% of limits.max_tcp_speed_mm_s",
                                       "  success: The held object in (or resting on) the target once released "
                                       "(placed)."]
    assert blocks["MOVE_TO_POSE"][-2] == ("  risk: speed_mm_s over 80% of limits.max_tcp_speed_mm_s. "
                                          f"{hook_doc(REGISTRY['MOVE_TO_POSE'].risk)}")
    assert blocks["WAIT"][-2:] == ["  risk: none", "  success: No condition of its own."]


# ---------------------------------------------------------------------- limits and review keyed on the parameter


@pytest.mark.parametrize(("unit", "limit"), [("mm/s", "limits.max_tcp_speed_mm_s"),
                                             ("deg/s", "limits.max_joint_speed_deg_s")])
def test_an_upper_bound_above_the_limit_its_unit_implies_is_a_config_error(unit, limit):
    reg = Registry()
    reg.add(_toy(params=common(pace=Param("number", "how fast", unit, "plan_bounds.hover_mm", default=45.0))))
    with pytest.raises(ConfigError) as err:
        reg.check(CFG)
    (key, reason), = err.value.problems
    assert key == "plan_bounds.hover_mm" and err.value.file.endswith("robot.yaml")
    assert f"the bound's upper end 250 (plan_bounds.hover_mm) exceeds {limit}" in reason
    assert "(action TOY, parameter pace)" in reason


def test_sdk_unit_parameters_name_their_limit_and_are_held_to_it():
    assert REGISTRY["CLOSE_GRIPPER"].params["force_sdk"].limit_key == "limits.gripper_max_force"
    assert REGISTRY["OPEN_GRIPPER"].params["speed_sdk"].limit_key == "limits.gripper_max_speed"
    assert Param("number", "squeeze", "SDK units", "plan_bounds.hover_mm").limit_key is None   # no unit to go by
    reg = Registry()
    reg.add(_toy(params=common(squeeze=Param("number", "squeeze", "SDK units", "plan_bounds.hover_mm",
                                             default=50.0, limit="limits.gripper_max_force"))))
    with pytest.raises(ConfigError, match=r"250 \(plan_bounds.hover_mm\) exceeds limits.gripper_max_force 100"):
        reg.check(CFG)


def _step(action: str, **params: Any) -> Step:
    return validate({"goal": "g", "steps": [{"action": action, "params": params}]}, CFG).steps[0]


def test_review_flags_every_parameter_near_its_speed_or_force_cap_whatever_its_name():
    assert _step("CLOSE_GRIPPER", force_sdk=90, speed_sdk=250).risks == (
        "force_sdk 90 SDK units is over 80% of the 100 SDK units cap (limits.gripper_max_force)",
        "speed_sdk 250 SDK units is over 80% of the 300 SDK units cap (limits.gripper_max_speed)")
    assert _step("GO_HOME", joint_speed_deg_s=28).risks == (
        "joint_speed_deg_s 28 deg/s is over 80% of the 30 deg/s cap (limits.max_joint_speed_deg_s)",)
    assert _step("GO_HOME", joint_speed_deg_s=20).risks == ()
    assert _step("PLACE_ON", target=DEST, speed_mm_s=121).risks == (
        "speed_mm_s 121 mm/s is over 80% of the 150 mm/s cap (limits.max_tcp_speed_mm_s)",)
    toy = _toy(params=common(pace=Param("number", "how fast", "mm/s", ("plan_bounds.min_speed_mm_s",
                                                                        "limits.max_tcp_speed_mm_s"), default=20.0)))
    assert toy.risks(Step(0, "TOY", {"pace": 140.0}), CFG) == [
        "pace 140 mm/s is over 80% of the 150 mm/s cap (limits.max_tcp_speed_mm_s)"]
    assert toy.risks(Step(0, "TOY", {"pace": 100.0}), CFG) == []


def test_the_offline_planner_lets_the_gentlest_value_of_any_speed_parameter_win():
    from arrc_bt.planners.offline import OfflinePlanner

    REGISTRY.add(_toy("PACED", params=common(
        pace=Param("number", "how fast", "mm/s", ("plan_bounds.min_speed_mm_s", "limits.max_tcp_speed_mm_s"),
                   default=60.0),
        reach=Param("number", "how far", "mm", "plan_bounds.retreat_mm", default=100.0))), "test")
    try:
        step = {"action": "PACED", "params": {"pace": 60.0, "reach": 100.0}}
        assert OfflinePlanner._apply(step, {"PACED": {"pace": 90.0, "reach": 50.0}}, CFG)["params"] == {
            "pace": 60.0, "reach": 50.0}                  # a speed keeps the gentler value, a distance is set
        assert OfflinePlanner._apply(step, {"PACED": {"pace": 30.0}}, CFG)["params"]["pace"] == 30.0
    finally:
        REGISTRY.remove("PACED")


def test_go_home_defaults_to_its_own_joint_speed(tmp_path):
    assert _step("GO_HOME").params["joint_speed_deg_s"] == CFG.robot.defaults.joint_speed_deg_s
    cfg = edited_config(tmp_path, lambda d: d["defaults"].update(joint_speed_deg_s=12.0))
    plan = validate({"goal": "g", "steps": [{"action": "GO_HOME", "params": {}}]}, cfg)
    assert plan.steps[0].params["joint_speed_deg_s"] == 12.0 and cfg.robot.scan.arc.joint_speed_deg_s == 25.0


def test_the_approach_declares_its_hover_and_leaves_the_tolerance_to_the_judge():
    step = _step("APPROACH_OBJECT", target=TARGET, hover_mm=90)
    assert REGISTRY["APPROACH_OBJECT"].success(step, None) == {"hovering": {"object": TARGET, "height_mm": 90}}


# ------------------------------------------------------------------------------ prepare: a config's own actions


def edited_config(tmp_path: Any, change: Any = None, planning: Any = None) -> Any:
    """A copy of the shipped config with robot.yaml (and planning.yaml) changed as data."""
    import yaml

    cfg_dir = tmp_path / "config"
    if not cfg_dir.exists():
        shutil.copytree(CFG.root, cfg_dir)
    for name, fn in (("robot.yaml", change), ("planning.yaml", planning)):
        if fn is not None:
            data = yaml.safe_load((cfg_dir / name).read_text())
            fn(data)
            (cfg_dir / name).write_text(yaml.safe_dump(data))
    return load_config(cfg_dir)


def with_toy_module(d: dict[str, Any], path: str = "actions/nudge_z.py") -> None:
    d["plan_bounds"]["nudge_mm"] = [-40.0, 40.0]
    d["action_modules"] = [path]


def test_a_missing_bound_is_a_config_error_from_resolve_bound_and_prepare(tmp_path):
    cfg = edited_config(tmp_path, lambda d: d["plan_bounds"].pop("grasp_offset_mm"))
    with pytest.raises(ConfigError) as err:
        REGISTRY["DESCEND_TO_GRASP"].params["offset_mm"].bound(cfg)
    assert err.value.file == str(cfg.root / "robot.yaml")
    assert err.value.problems[0][0] == "plan_bounds.grasp_offset_mm"
    with pytest.raises(ConfigError, match=r"robot.yaml: defaults.nudge_mm: defaults.nudge_mm is not in the config"):
        resolve(cfg, "defaults.nudge_mm")
    with pytest.raises(ConfigError, match=r"robot.yaml: robot.nudge_mm: unknown section 'robot'"):
        resolve(cfg, "robot.nudge_mm")
    with pytest.raises(ConfigError, match=r"plan_bounds.grasp_offset_mm: .*action DESCEND_TO_GRASP, "
                                          r"parameter offset_mm"):
        prepare(cfg)


def test_prepare_registers_the_modules_a_config_lists_once(tmp_path):
    shutil.copytree(CFG.root, tmp_path / "config")
    (tmp_path / "config" / "actions").mkdir()
    (tmp_path / "config" / "actions" / "nudge_z.py").write_text(textwrap.dedent(TOY_MODULE))
    cfg = edited_config(tmp_path, with_toy_module)
    assert "NUDGE_Z" not in REGISTRY
    try:
        assert prepare(cfg) is REGISTRY and "NUDGE_Z" in ACTIONS
        version = REGISTRY.version
        prepare(cfg)
        prepare(load_config(cfg.root))                  # another Config of the same folder: the same file
        assert REGISTRY.version == version
        assert validate(toy_plan(-25), cfg).steps[0].params["dz_mm"] == -25
    finally:
        REGISTRY.remove("NUDGE_Z")


@pytest.mark.parametrize(("content", "message"), [
    (None, r"actions/nudge_z.py: no such file"),
    ("def broken(:\n", r"actions/nudge_z.py: SyntaxError"),
    ("X = 1\n", r"actions/nudge_z.py: RegistryError: .* defines no ACTION"),
])
def test_a_missing_or_bad_action_module_is_a_config_error_naming_robot_yaml_and_the_key(tmp_path, content, message):
    shutil.copytree(CFG.root, tmp_path / "config")
    if content is not None:
        (tmp_path / "config" / "actions").mkdir()
        (tmp_path / "config" / "actions" / "nudge_z.py").write_text(content)
    cfg = edited_config(tmp_path, with_toy_module)
    before = set(REGISTRY)
    with pytest.raises(ConfigError, match=rf"robot.yaml: action_modules\[0\]: {message}"):
        prepare(cfg)
    assert set(REGISTRY) == before


def test_generic_skeletons_naming_an_unknown_action_are_a_config_error(tmp_path):
    cfg = edited_config(tmp_path, planning=lambda d: d["offline"]["generic"]["pick"].append("FLY"))
    with pytest.raises(ConfigError, match=r"planning.yaml: offline.generic.pick: unknown action\(s\) \['FLY'\]"):
        prepare(cfg)


# ------------------------------------------------------------------------------------ scripts refuse cleanly


def test_open_gripper_refuses_a_command_outside_the_gripper_limits():
    ex, cell = scripted_executor()
    width = cell.gripper.state().width_mm
    _, action = drive(ex, "OPEN_GRIPPER", Step(0, "OPEN_GRIPPER", {"width_mm": 200.0, "speed_sdk": 200.0}))
    assert action.failure_kind is FailureKind.REFUSED and "outside the stroke" in action.reason
    assert cell.gripper.state().width_mm == width
    _, action = drive(ex, "OPEN_GRIPPER", Step(0, "OPEN_GRIPPER", {"width_mm": 80.0, "speed_sdk": 900.0}))
    assert action.failure_kind is FailureKind.REFUSED and "gripper_max_speed" in action.reason


def test_place_pose_fails_with_a_reason_instead_of_an_assertion():
    ex, _ = scripted_executor()
    step = _step("PLACE_ON", target=DEST)
    with pytest.raises(ActionFailed, match=r"'tray' has not been observed") as err:
        place_pose(ex, step, None)
    assert err.value.kind is FailureKind.NOT_FOUND
    progress, action = drive(ex, "SCAN_HORIZONTAL", _step("SCAN_AREA", target=DEST))
    assert progress == Progress.SUCCESS and action.reason == ""
    with pytest.raises(ActionFailed, match=r"nothing is held") as err:
        place_pose(ex, step, ex.world.estimate(DEST, ex.now()))
    assert err.value.kind is FailureKind.REFUSED


# --------------------------------------------------------------------------------- a toy action from a file

#: The toy action: the example module users copy (examples/actions/nudge_z.py), written anew into a temporary
#: folder by each test so the test proves "a module outside the package", not "a file in the checkout".
TOY_MODULE = (Path(__file__).resolve().parent.parent / "examples" / "actions" / "nudge_z.py").read_text()


@pytest.fixture
def toy(tmp_path):
    """The toy module registered, a config copy with its bound; unregistered afterwards."""
    module = tmp_path / "nudge_z.py"
    module.write_text(textwrap.dedent(TOY_MODULE))
    cfg = edited_config(tmp_path, lambda d: d["plan_bounds"].update(nudge_mm=[-40.0, 40.0]))
    added = REGISTRY.register_module(module)
    try:
        yield cfg, added
    finally:
        REGISTRY.remove("NUDGE_Z")


def toy_plan(dz: float) -> dict[str, Any]:
    return {"goal": "nudge", "steps": [{"action": "NUDGE_Z", "params": {"dz_mm": dz}}]}


def test_a_toy_action_is_validated_listed_and_prompted(toy):
    cfg, added = toy
    assert [a.name for a in added] == ["NUDGE_Z"]
    plan = validate(toy_plan(-25), cfg)
    assert plan.steps[0].params == {"dz_mm": -25, "speed_mm_s": 20.0, "timeout_sec": 30.0, "retries": 1}
    with pytest.raises(PlanError) as err:
        validate(toy_plan(55), cfg)
    assert "55 is above the maximum 40.0 (plan_bounds.nudge_mm)" in str(err.value)
    schema = plan_schema(cfg)
    assert "NUDGE_Z" in schema["properties"]["steps"]["items"]["properties"]["action"]["enum"]
    assert "- NUDGE_Z.dz_mm: -40..40 mm (plan_bounds.nudge_mm)" in constraints_text(cfg)
    assert "- NUDGE_Z(dz_mm* [mm], speed_mm_s [mm/s]" in actions_text()
    assert "NUDGE_Z\n  Move the TCP straight up or down" in catalogue_text(cfg)


def test_a_toy_action_without_its_bound_in_config_is_a_clear_error(toy):
    with pytest.raises(ConfigError, match=r"plan_bounds.nudge_mm.*action NUDGE_Z, parameter dz_mm"):
        validate(toy_plan(5), CFG)


def test_a_toy_action_compiles_renders_and_runs_on_scripted_ports(toy):
    cfg, _ = toy
    cell, scene = scripted_cell(cfg)
    z0 = scene.tcp()[2, 3]
    status, context, task = run_plan(cell, ScriptedPerception(scene), toy_plan(-25)["steps"], cfg)
    assert status == "SUCCESS", [str(f) for f in context.failures]
    assert "[1] NUDGE_Z(dz_mm=-25, speed_mm_s=20)" in review_text(task.root, context.state.plans[0])
    assert scene.tcp()[2, 3] == pytest.approx(z0 - 25, abs=0.5)


@pytest.mark.sim
def test_a_toy_action_runs_in_the_twin(toy):
    from arrc_bt.backends import make_cell
    from arrc_bt.perception import TagPerception

    cfg, _ = toy
    with make_cell(cfg) as cell:
        z0 = kin.fk(cell.arm.joint_positions(), cfg.gripper.tcp_offset_mm)[2, 3]
        status, context, _ = run_plan(cell, TagPerception.from_config(cfg), toy_plan(-25)["steps"], cfg)
        z1 = kin.fk(cell.arm.joint_positions(), cfg.gripper.tcp_offset_mm)[2, 3]
    assert status == "SUCCESS", [str(f) for f in context.failures]
    assert z1 == pytest.approx(z0 - 25, abs=2.0)


def test_failure_kinds_are_the_enum():
    cell, scene = scripted_cell(CFG)
    status, context, _ = run_plan(cell, ScriptedPerception(scene, hidden=("bottle",)),
                                  [{"action": "APPROACH_OBJECT", "params": {"target": "bottle", "retries": 0}}])
    assert status == "FAILURE"
    assert context.failures[0].kind is FailureKind.NOT_FOUND
    assert "'bottle' has not been observed" in context.failures[0].reason
