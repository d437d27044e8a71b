"""02: tick a compiled tree on scripted ports, and watch the guards work.

The scripted cell (``arrc_bt.scripted``) is an in-memory arm, gripper and camera: the real action scripts, the
real safety gates, ruckig and the compiled py_trees tree all run, but no simulator or device is needed and a
whole pick-and-place takes a fraction of a second. Every ``yield`` of an action script is one control tick;
the runner ticks at the control rate of ``config/robot.yaml`` on the cell's own clock.

Run 1 picks the screwdriver and places it in the tray. Run 2 hides the bottle from perception: the scan's
horizontal sweep fails, the arc scan fails too, and the tree ends in the emergency retreat with the failure
kinds and reasons a replanner would get.

    .venv/bin/python examples/02_tick_on_scripted_ports.py
"""

from __future__ import annotations

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.actions import REGISTRY
from arrc_bt.compiler import Compiler
from arrc_bt.config import Config, load_config
from arrc_bt.context import TaskContext
from arrc_bt.executor import CellExecutor
from arrc_bt.objects import load_objects
from arrc_bt.plan import validate
from arrc_bt.runner import Runner
from arrc_bt.safety import SafetyMode
from arrc_bt.scripted import ScriptedPerception, scripted_cell
from arrc_bt.world import WorldModel

PICK_AND_PLACE = [
    {"action": "OPEN_GRIPPER", "params": {}},
    {"action": "SCAN_AREA", "params": {"target": "screwdriver"}},
    {"action": "APPROACH_OBJECT", "params": {"target": "screwdriver"}},
    {"action": "DESCEND_TO_GRASP", "params": {"target": "screwdriver"}},
    {"action": "CLOSE_GRIPPER", "params": {}},
    {"action": "RETREAT_Z", "params": {}},
    {"action": "PLACE_ON", "params": {"target": "tray"}},
    {"action": "OPEN_GRIPPER", "params": {}},
    {"action": "GO_HOME", "params": {}},
]


def tick(config: Config, steps: list[dict], hidden: tuple[str, ...] = ()) -> tuple[str, TaskContext, object]:
    """Validate, compile and tick ``steps`` on a fresh scripted cell; the final status, the context, the scene."""
    cell, scene = scripted_cell(config)
    context = TaskContext.create(cell.clock, world=WorldModel.from_config(config))
    executor = CellExecutor(cell, config, context, ScriptedPerception(scene, hidden=hidden),
                            load_objects(config.objects_file), SafetyMode.for_cell(cell), actions=REGISTRY)
    plan = validate({"goal": "example", "steps": steps}, config)
    task = Compiler(config, executor, context, executor).compile(plan, replanner=None, max_replans=0)
    runner = Runner(task, cell.advance, config.robot.control.period_s)
    result = runner.run(max_ticks=20_000)
    print(f"{result.status} after {result.ticks} ticks, {result.sim_time_s:.1f} s on the cell's clock "
          f"({result.wall_time_s * 1000:.0f} ms wall)")
    return result.status, context, scene


def main() -> None:
    config = load_config()

    print("run 1: pick the screwdriver, place it in the tray")
    _, context, scene = tick(config, PICK_AND_PLACE)
    moves = [e["what"] for e in context.events.of_kind("move")]
    print(f"  {len(moves)} gated moves, e.g. {moves[:3]}")
    tray = scene.object_T("tray")[:3, 3]
    screwdriver = scene.object_T("screwdriver")[:3, 3]
    print(f"  screwdriver now {np.linalg.norm(screwdriver[:2] - tray[:2]):.0f} mm from the tray centre (xy), "
          f"arm at TCP z {kin.fk(scene.arm.q, config.gripper.tcp_offset_mm)[2, 3]:.0f} mm")

    print("\nrun 2: look for a bottle that perception cannot see")
    steps = [{"action": "SCAN_AREA", "params": {"target": "bottle", "timeout_sec": 60, "retries": 0}}]
    _, context, _ = tick(config, steps, hidden=("bottle",))
    for failure in context.failures:
        print(f"  {failure.kind.value:<10} {failure}")


if __name__ == "__main__":
    main()
