"""Stacking onto a surface object's top ("put the cube on the box"): the support is that object's top face at
its pose, and the placed object must stand there: its footprint on the face, its centre of mass inside the
contact by the placement error, not tipping before the tilt the success check still calls upright. Geometry
from config/objects.yaml; no physics here (tests/test_recovery.py stacks in the twin)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from arrc_bt.config import load_config
from arrc_bt.kinematics import pose
from arrc_bt.manipulation import manipulation
from arrc_bt.objects import load_objects
from arrc_bt.safety.support import object_support, stability

CONFIG = load_config()
LIBRARY = load_objects(CONFIG.objects_file)
M = manipulation(CONFIG)
LIMITS = dict(min_fraction=M.placement.stack_support_fraction, min_margin_mm=M.grasping.position_uncertainty_mm,
              min_tip_deg=CONFIG.success.resting_on.max_tilt_deg.default)


def _on(held: str, dest: str, dx: float = 0.0, dy: float = 0.0, yaw: float = 0.0, dest_yaw: float = 0.0):
    """``held`` with its centre of mass over the point (dx, dy) of ``dest``'s top face, turned by ``yaw``;
    ``dest`` itself turned by ``dest_yaw`` somewhere on the table (the check works in its frame)."""
    T_dest = pose((412.0, -37.0, 40.0), (0.0, 0.0, dest_yaw))
    support = object_support(dest, LIBRARY[dest], T_dest)
    com = LIBRARY[held].center_of_mass_mm()
    T = pose((0.0, 0.0, 0.0), (0.0, 0.0, yaw))
    T[:2, 3] = np.array([dx, dy]) - T[:2, :2] @ com[:2]
    return stability(LIBRARY[held], T, support, **LIMITS)


@pytest.mark.parametrize("held, dest", [("cube", "box"), ("box", "tea_box"), ("can", "box"), ("sponge", "cube")])
def test_objects_that_stand_on_the_top_face_are_accepted(held, dest):
    st = _on(held, dest, dest_yaw=37.0)
    assert st.ok, st.why
    assert st.support_fraction >= LIMITS["min_fraction"] and st.tip_deg >= LIMITS["min_tip_deg"]


def test_the_cube_on_the_lid_with_every_number_right():
    """45 mm cube on the 70 x 50 mm lid, centred: it rests with all of its footprint, its centre of mass is
    22.5 mm from the nearest contact edge and 22.5 mm up: it tips at atan((22.5 - 3) / 22.5)."""
    st = _on("cube", "box")
    assert st.support_fraction == pytest.approx(1.0)
    assert st.com_margin_mm == pytest.approx(22.5, abs=0.1)
    assert st.com_height_mm == pytest.approx(22.5, abs=0.1)
    expected = math.degrees(math.atan2(22.5 - LIMITS["min_margin_mm"], 22.5))
    assert st.tip_deg == pytest.approx(expected, abs=0.1)


def test_a_centre_of_mass_off_the_lid_is_refused_with_the_numbers():
    """The cube set down 30 mm along the lid's 70 mm side: its centre of mass is 5 mm from the lid's edge, over
    the placement error but tipping at under the tilt threshold; 40 mm: beyond the edge."""
    near = _on("cube", "box", dx=30.0)
    assert not near.ok and "tips over" in near.why and "'box'" in near.why
    off = _on("cube", "box", dx=40.0)
    assert not off.ok and off.com_margin_mm < 0


def test_a_tall_narrow_object_on_a_small_top_tips_and_the_reason_says_why():
    """A bottle on another bottle's 36 mm cap: its centre of mass 87 mm up, 18 mm from the edge: it would tip at
    under 10 degrees (the height/width ratio)."""
    st = _on("bottle", "bottle")
    assert not st.ok
    assert "87 mm high" in st.why and "tips over at" in st.why and "max_tilt_deg" in st.why


def test_a_long_object_across_a_small_lid_rests_on_too_little_of_it():
    """The screwdriver's handle across the 50 mm side of the lid meets under the support fraction; along the
    70 mm side it rests on most of the lid and stands (its centre of mass is 20 mm up)."""
    across = _on("screwdriver", "box", yaw=90.0)
    assert not across.ok and "stack_support_fraction" in across.why
    along = _on("screwdriver", "box", yaw=0.0)
    assert along.ok, along.why


def test_the_contact_is_the_footprint_clipped_to_the_face():
    st = _on("sponge", "cube", dx=0.0)
    xs, ys = st.contact[:, 0], st.contact[:, 1]
    assert xs.max() - xs.min() == pytest.approx(45.0, abs=0.5) and ys.max() - ys.min() == pytest.approx(45.0, abs=0.5)
