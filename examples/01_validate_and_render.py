"""01: validate a plan against the cell's limits, then read the tree it compiles to.

A plan is data. ``validate`` checks it against the JSON Schema generated from the action registry, with every
bound taken from ``config/``, and lists every problem at once; it never clamps. A valid plan compiles into the
guarded tree ``arrc run`` would tick; here it is compiled for review only, so nothing can move.

    .venv/bin/python examples/01_validate_and_render.py
"""

from __future__ import annotations

import json
from pathlib import Path

from arrc_bt.compiler import compile_plan
from arrc_bt.config import load_config
from arrc_bt.context import TaskContext
from arrc_bt.lifecycle import review_only_factory
from arrc_bt.plan import PlanError, validate
from arrc_bt.ports import ManualClock
from arrc_bt.render import review_text

PLANS = Path(__file__).resolve().parent / "plans"


def main() -> None:
    config = load_config()

    # 1. A plan that asks for more than the cell allows is refused, with the step, the value and the limit.
    try:
        validate((PLANS / "invalid_overspeed.json").read_text(), config)
    except PlanError as err:
        print(f"refused, {len(err.issues)} problem(s):")
        for issue in err.issues:
            print(f"  {issue}")

    # 2. A valid plan comes back with every default filled in (defaults are inside the bounds, never clamps).
    plan = validate((PLANS / "screwdriver_to_tray.json").read_text(), config)
    print(f"\nvalid: {plan.goal!r}, {len(plan.steps)} steps; step 3 as it will run:")
    print("  " + json.dumps(plan.to_json()["steps"][2]))

    # 3. The tree it compiles to: every step behind SafetyGate -> Retry -> Timeout, the scan fallback, the
    #    replan node and the emergency retreat. Read this before anything moves.
    task = compile_plan(plan, config, review_only_factory, TaskContext.create(ManualClock()))
    print()
    print(review_text(task.root, plan, ascii_only=True))


if __name__ == "__main__":
    main()
