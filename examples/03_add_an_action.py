"""03: add an action to the vocabulary: one module, plus its bound in config/robot.yaml.

The module (``examples/actions/nudge_z.py``) declares the action's name, what it does, its parameters (unit,
the config key of each bound, default) and its script. A config lists it under ``action_modules`` and gives the
new parameter its range under ``plan_bounds``; ``arrc_bt.actions.prepare(config)`` (which ``arrc`` runs before
anything plans or moves) registers and checks it. From then on the validator, the schema an LLM is given, the
prompt's action list, ``arrc actions`` and the compiler know it. Here the config is a temporary copy, so the
checkout is left untouched.

    .venv/bin/python examples/03_add_an_action.py
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from arrc_bt.actions import REGISTRY, catalogue_text, prepare
from arrc_bt.config import load_config
from arrc_bt.plan import PlanError, validate

MODULE = Path(__file__).resolve().parent / "actions" / "nudge_z.py"


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        config_dir = Path(tmp) / "config"
        shutil.copytree(load_config().root, config_dir)
        shutil.copytree(MODULE.parent, config_dir / "actions")
        # The two lines a user adds to robot.yaml: the module, and the new parameter's bound.
        robot = config_dir / "robot.yaml"
        robot.write_text(robot.read_text().replace("plan_bounds:\n", "plan_bounds:\n  nudge_mm: [-40.0, 40.0]\n", 1)
                         + "\naction_modules: [actions/nudge_z.py]\n")
        config = load_config(config_dir)

        prepare(config)
        try:
            listing = catalogue_text(config)
            print(listing[listing.index("NUDGE_Z"):].split("\n\n")[0].rstrip())
            plan = validate({"goal": "nudge down", "steps": [{"action": "NUDGE_Z", "params": {"dz_mm": -25}}]},
                            config)
            print(f"\nvalid: {plan.steps[0].describe()}")
            try:
                validate({"goal": "too far", "steps": [{"action": "NUDGE_Z", "params": {"dz_mm": 55}}]}, config)
            except PlanError as err:
                print(f"refused: {err.issues[0]}")
        finally:
            REGISTRY.remove("NUDGE_Z")


if __name__ == "__main__":
    main()
