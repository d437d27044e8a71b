"""A place an object was picked from, once the object is put down elsewhere, is free: the depth the scan saw there
was the object's own, so it must not come back as "an untagged obstacle seen in depth" (it blocked the retry of a
move-aside in the twin). Real PyBullet scene, real depth into the real height map."""

from __future__ import annotations

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.safety.collision import ToolModel, tool_contact
from executors import executor_on, look_down_at

pytestmark = pytest.mark.sim

CFG = load_config()


def _probe() -> ToolModel:
    return ToolModel(np.zeros((1, 3)), np.zeros(1, dtype=int), ("probe",), ((np.zeros(3), np.zeros(3)),))


def test_the_place_an_object_was_picked_from_is_free_once_it_is_put_down_elsewhere():
    from arrc_bt.backends import make_cell

    cell = make_cell(CFG, scene="default")
    try:
        ex = executor_on(cell, CFG)
        est = look_down_at(ex, "box")
        old = ex.object_pose("box", est)
        top = float(old[2, 3] + ex.spec("box").height_mm())
        down = np.array([kin.down_pose((old[0, 3], old[1, 3], z), 0.0) for z in np.linspace(top + 40, top - 20, 13)])

        ex.state.target("box").pose = old                   # picked from there ...
        ex.world.forget("box")
        elsewhere = old.copy()
        elsewhere[1, 3] += 200.0
        ex.placed["box"] = elsewhere                         # ... and put down 200 mm away
        assert tool_contact(down, _probe(), ex.obstacles(contact=set())) is None

        ex.placed.clear()                                    # not put down anywhere: its depth is still all we know
        hit = tool_contact(down, _probe(), ex.obstacles(contact=set()))
        assert hit is not None and "untagged" in hit.obstacle, hit
    finally:
        cell.close()
