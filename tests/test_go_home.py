"""GO_HOME from low beside something tall: the joint arc home would sweep the fingers through it, so the hand
rises straight up first (real PyBullet scene, the bottle seen by its tag)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.actions.go_home import go_home
from arrc_bt.config import load_config
from arrc_bt.plan import validate
from executors import executor_on

pytestmark = pytest.mark.sim

CFG = load_config()
#: multi-object trial family_tray_anywhere seed 278: a box put down beside the standing bottle in the tray, the
#: hand retreated to 220 mm, below the bottle's cap, and the arc home crossed the bottle
SCENE = """description: a standing bottle between a low hand and home
fixed:
  - {object: bottle, xy_mm: [431.0, 170.0], yaw_deg: 0.0}
"""
START = (397.0, 280.0, 220.0)


def test_go_home_from_below_a_tall_neighbour_rises_first_and_never_touches_it(tmp_path):
    from arrc_bt.backends import make_cell

    root = tmp_path / "config"
    shutil.copytree(CFG.root, root)
    (root / "scenes" / "bottle_beside.yaml").write_text(SCENE)
    cfg = load_config(root)
    step = validate({"goal": "g", "steps": [{"action": "GO_HOME", "params": {}}]}, cfg).steps[0]
    with make_cell(cfg, scene="bottle_beside") as cell:
        ex = executor_on(cell, cfg)
        context = ex.context
        for xyz in ((431.0, 120.0, 480.0), START):            # a look that reads the cap's tag, then the start
            res = kin.ik(kin.down_pose(xyz, 0.0), ex.q(), ex.offset)
            assert res.ok, res.reason
            cell.handles.robot.reset_joints(res.q)
            if xyz != START:
                for _ in ex.observe():
                    cell.advance(ex.period)
        assert ex.world.estimate("bottle", ex.now()) is not None
        home = np.radians(cfg.robot.poses.home_joints_deg)
        script, touched, low = go_home(ex, step), [], []
        for _ in range(int(60.0 / ex.period)):
            try:
                next(script)
            except StopIteration:
                break
            cell.advance(ex.period)
            touched.extend(c for c in cell.ground_truth.contacts("bottle") if c == "robot")
            low.append(ex.tcp()[2, 3])
        else:
            raise AssertionError("GO_HOME did not finish")
        moves = [e["what"] for e in context.events.events if e.get("event") == "move"]
        assert moves[0].startswith("go home: rise to"), moves
        assert not touched
        assert np.allclose(ex.q(), home, atol=np.radians(1.0))
