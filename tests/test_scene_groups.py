"""Rigid groups in scene files: members placed relative to a group frame drawn as one, jittered per member, checked
at load; and the occluded family built from one (the screwdriver's tag hidden from the top-down sweep in every
draw, some arc view seeing under the plate). Pure geometry: no physics."""

from __future__ import annotations

import dataclasses
import functools
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from arrc_bt import kinematics as kin
from arrc_bt.config import DEFAULT_CONFIG_DIR, ConfigError, load_config
from arrc_bt.objects import load_objects
from arrc_bt.perception import hand_eye_matrix
from arrc_bt.scene import PlacedObject, clearance_mm, load_layout, load_scene_spec, resolve

CONFIG = load_config()
LIBRARY = load_objects(CONFIG.objects_file)
TOP = LIBRARY.table.top_z_mm
FAMILY = "family_occluded"

NOOK = {"name": "nook", "region": {"x_mm": [472.9, 472.9], "y_mm": [35.9, 35.9]}, "yaw_deg": [35.0, 35.0],
        "members": [{"object": "shelf"}, {"object": "screwdriver", "xy_mm": [0.0, 98.0], "yaw_deg": 90.0}]}


def _scene(tmp_path: Path, body: dict) -> str:
    """A config folder of its own holding scene ``t``; returns the folder."""
    cfg_dir = tmp_path / "config"
    shutil.copytree(DEFAULT_CONFIG_DIR, cfg_dir)
    (cfg_dir / "scenes" / "t.yaml").write_text(yaml.safe_dump(body), encoding="utf-8")
    return str(cfg_dir)


def _layout(tmp_path: Path, body: dict, seed: int = 0):
    return load_layout(load_config(_scene(tmp_path, body)), "t", seed)


def _in_shelf_frame(shelf: PlacedObject, xy: tuple[float, float]) -> np.ndarray:
    """A world point (mm) in the shelf's frame."""
    c, s = math.cos(math.radians(shelf.yaw_deg)), math.sin(math.radians(shelf.yaw_deg))
    d = np.subtract(xy, shelf.xy_mm)
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])


def _yaw_to_shelf(shelf: PlacedObject, other: PlacedObject) -> float:
    return (other.yaw_deg - shelf.yaw_deg + 180.0) % 360.0 - 180.0


# ------------------------------------------------------------------------------------------ the schema


def test_members_are_placed_relative_to_the_group_frame(tmp_path):
    """The paper's layout written as a group at the fixed scene's shelf pose gives the fixed scene's poses."""
    layout = _layout(tmp_path, {"groups": [NOOK]})
    fixed = load_layout(CONFIG, "occluded_screwdriver")
    for label in ("shelf", "screwdriver"):
        assert np.allclose(layout[label].xy_mm, fixed[label].xy_mm, atol=0.1), label
        assert layout[label].yaw_deg == pytest.approx(fixed[label].yaw_deg, abs=1e-6), label


def test_the_group_moves_as_one_and_jitter_stays_in_its_ranges(tmp_path):
    nook = {**NOOK, "region": {"x_mm": [420.0, 520.0], "y_mm": [-60.0, 60.0]}, "yaw_deg": [15.0, 165.0]}
    nook["members"] = [{"object": "shelf"},
                       {"object": "screwdriver", "xy_mm": [0.0, 98.0], "yaw_deg": 90.0,
                        "jitter": {"along_mm": [0.0, 20.0], "across_mm": [-5.0, 5.0], "yaw_deg": [-4.0, 4.0]}}]
    cfg = load_config(_scene(tmp_path, {"groups": [nook]}))
    spec = load_scene_spec(cfg.scene_file("t"), LIBRARY, cfg)
    shelves, rel = [], []
    for seed in range(40):
        layout = resolve(spec, LIBRARY, cfg, seed)
        shelves.append((*layout["shelf"].xy_mm, layout["shelf"].yaw_deg))
        x, y = _in_shelf_frame(layout["shelf"], layout["screwdriver"].xy_mm)
        # the screwdriver's own x axis is the shelf's +y: along = y - 98, across = -x
        rel.append((y - 98.0, -x, _yaw_to_shelf(layout["shelf"], layout["screwdriver"]) - 90.0))
    shelves, rel = np.array(shelves), np.array(rel)
    assert (shelves[:, 0] >= 420).all() and (shelves[:, 0] <= 520).all() and (np.abs(shelves[:, 1]) <= 60).all()
    assert (shelves[:, 2] >= 15).all() and (shelves[:, 2] <= 165).all() and np.ptp(shelves[:, 2]) > 100
    assert (rel[:, 0] >= -1e-6).all() and (rel[:, 0] <= 20 + 1e-6).all() and np.ptp(rel[:, 0]) > 12
    assert (np.abs(rel[:, 1]) <= 5 + 1e-6).all() and np.ptp(rel[:, 1]) > 5
    assert (np.abs(rel[:, 2]) <= 4 + 1e-6).all() and np.ptp(rel[:, 2]) > 5


def test_same_seed_same_layout_and_seeds_differ():
    a, b = load_layout(CONFIG, FAMILY, 11), load_layout(CONFIG, FAMILY, 11)
    assert [(o.label, o.xy_mm, o.yaw_deg) for o in a.objects] == [(o.label, o.xy_mm, o.yaw_deg) for o in b.objects]
    assert load_layout(CONFIG, FAMILY, 12)["shelf"].xy_mm != a["shelf"].xy_mm


def test_members_overlapping_at_a_jitter_extreme_are_refused_at_load(tmp_path):
    nook = {**NOOK, "members": [{"object": "shelf"},
                                {"object": "screwdriver", "xy_mm": [0.0, 98.0], "yaw_deg": 90.0,
                                 "jitter": {"along_mm": [-60.0, 0.0]}}]}   # 60 mm deeper: the butt in the back wall
    with pytest.raises(ConfigError) as err:
        _layout(tmp_path, {"groups": [nook]})
    text = str(err.value)
    assert "t.yaml: groups[0].members[1]" in text and "'screwdriver' overlaps 'shelf' (members[0])" in text
    assert "along -60 mm" in text


@pytest.mark.parametrize("member, key, words", [
    ({"object": "spanner"}, "groups[0].members[1].object", "unknown object 'spanner'"),
    ({"object": "box", "jitter": {"along_mm": [5.0, -5.0]}}, "groups[0].members[1].jitter.along_mm", "min 5.0 > max"),
    ({"object": "box", "rest": "side"}, "groups[0].members[1].rest", "no rest pose 'side'"),
])
def test_a_wrong_member_is_named_by_file_and_key(tmp_path, member, key, words):
    with pytest.raises(ConfigError) as err:
        _layout(tmp_path, {"groups": [{**NOOK, "members": [{"object": "shelf"}, member]}]})
    assert f"t.yaml: {key}: " in str(err.value) and words in str(err.value)


def test_an_object_in_a_group_and_elsewhere_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"random\[0\]\.object: 'screwdriver' is already placed by groups\[0\]"):
        _layout(tmp_path, {"groups": [NOOK], "random": [{"object": "screwdriver"}],
                           "region": {"x_mm": [300.0, 600.0], "y_mm": [-250.0, 250.0]}})


def test_a_group_that_cannot_be_placed_names_scene_seed_and_group(tmp_path):
    """Out of the workspace (the screwdriver's grasp point beyond x 650) at every draw of the group."""
    far = {**NOOK, "region": {"x_mm": [660.0, 700.0], "y_mm": [0.0, 10.0]}, "yaw_deg": [-100.0, -80.0]}
    with pytest.raises(ConfigError) as err:
        _layout(tmp_path, {"groups": [far], "max_tries": 20}, seed=4)
    assert "groups[0]: scene 't' seed 4: could not place group 'nook' (shelf, screwdriver)" in str(err.value)


# -------------------------------------------------------------------------- the occluded family's geometry


def _crosses(p: np.ndarray, q: np.ndarray, obj: PlacedObject, parts: range | None = None) -> bool:
    """Does the segment p -> q (world, mm) pass through one of the object's box parts (slab test)?"""
    T_obj = obj.T_world_object(TOP)
    all_parts = obj.spec.all_parts()
    for part in (all_parts[i] for i in (parts or range(len(all_parts)))):
        T_inv = np.linalg.inv(T_obj @ part.transform())
        a, b = T_inv[:3, :3] @ p + T_inv[:3, 3], T_inv[:3, :3] @ q + T_inv[:3, 3]
        h, d = part.half_extents_mm(), b - a
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-h - a) / d, (h - a) / d
        lo = np.where(d == 0, np.where(np.abs(a) <= h, -np.inf, np.inf), np.minimum(t1, t2))
        hi = np.where(d == 0, np.where(np.abs(a) <= h, np.inf, -np.inf), np.maximum(t1, t2))
        if max(0.0, lo.max()) <= min(1.0, hi.min()):
            return True
    return False


@functools.cache
def _sweep_cameras(step_mm: float = 15.0) -> tuple[np.ndarray, ...]:
    """Camera centres along the whole horizontal sweep loop (at the home pose's wrist yaw) and at home."""
    scan, offset = CONFIG.robot.scan.horizontal, CONFIG.gripper.tcp_offset_mm
    H = hand_eye_matrix(CONFIG.camera.hand_eye)
    home_q = np.radians(CONFIG.robot.poses.home_joints_deg)
    home = kin.fk(home_q, offset)
    yaw = math.degrees(math.atan2(home[1, 0], home[0, 0]))
    wps = [np.array(w, float) for w in scan.waypoints_xy_mm]
    points = [a + (b - a) * i / n for a, b in zip(wps, wps[1:] + wps[:1])
              for n in [int(np.linalg.norm(b - a) // step_mm) + 1] for i in range(n)]
    tcp_to_flange = np.linalg.inv(kin.pose(offset, (0.0, 0.0, 0.0)))
    cams = [(kin.down_pose((x, y, scan.height_mm), yaw) @ tcp_to_flange @ H)[:3, 3] for x, y in points]
    return (*cams, (kin.fk(home_q) @ H)[:3, 3])


def _tag_points(obj: PlacedObject) -> np.ndarray:
    """The printed tag's four corners and its centre (5, 3), world mm."""
    T = obj.T_world_object(TOP) @ obj.spec.tag_in_object()
    h = obj.spec.tag.size_mm / 2
    local = np.array([[-h, -h, 0, 1], [h, -h, 0, 1], [h, h, 0, 1], [-h, h, 0, 1], [0, 0, 0, 1]], float)
    return (T @ local.T).T[:, :3]


def _arc_sees(T_cam: np.ndarray, corners: np.ndarray, shelf: PlacedObject, margin_px: float = 10.0) -> bool:
    """All four corners inside the arc view's image and none of their rays to the camera through the shelf."""
    K = CONFIG.camera.intrinsics
    c = (np.linalg.inv(T_cam) @ np.c_[corners, np.ones(len(corners))].T).T[:, :3]
    if (c[:, 2] <= 0).any():
        return False
    u, v = K.fx * c[:, 0] / c[:, 2] + K.cx, K.fy * c[:, 1] / c[:, 2] + K.cy
    if not ((u > margin_px) & (u < K.width - margin_px) & (v > margin_px) & (v < K.height - margin_px)).all():
        return False
    return not any(_crosses(p, T_cam[:3, 3], shelf) for p in corners)


@functools.cache
def _group_draws(n: int) -> tuple:
    """The family's group drawn for ``n`` seeds (the rest of the layout left out: it does not move the group)."""
    spec = load_scene_spec(CONFIG.scene_file(FAMILY), LIBRARY, CONFIG)
    alone = dataclasses.replace(spec, random=(), clutter=None)
    return tuple(resolve(alone, LIBRARY, CONFIG, seed) for seed in range(n))


def test_the_occluded_familys_tag_is_under_the_plate_and_hidden_from_every_sweep_camera():
    plate = [i for i, p in enumerate(LIBRARY["shelf"].all_parts()) if p.size_mm[2] < 10]   # the 6 mm plate
    assert len(plate) == 1
    for layout in _group_draws(50):
        shelf, sd = layout["shelf"], layout["screwdriver"]
        centre = _tag_points(sd)[4]
        xy = _in_shelf_frame(shelf, (centre[0], centre[1]))
        box = LIBRARY["shelf"].all_parts()[plate[0]].corners_mm()
        lo, hi = box.min(axis=0), box.max(axis=0)
        assert (lo[:2] < xy).all() and (xy < hi[:2]).all(), (layout.seed, xy)          # under the plate
        assert centre[2] < TOP + lo[2]                                                   # below its underside
        through_plate = range(plate[0], plate[0] + 1)
        seen_from = [cam.round() for cam in _sweep_cameras() if not _crosses(centre, cam, shelf, through_plate)]
        assert not seen_from, (layout.seed, seen_from[:3])


def test_some_arc_view_sees_the_whole_tag_under_the_plate_in_every_draw():
    H = hand_eye_matrix(CONFIG.camera.hand_eye)
    views = [kin.fk(np.radians(q)) @ H for _, q in CONFIG.robot.scan.arc.views()]
    for layout in _group_draws(50):
        corners = _tag_points(layout["screwdriver"])[:4]
        assert any(_arc_sees(T, corners, layout["shelf"]) for T in views), layout.seed


def test_the_occluded_family_is_the_occluded_tasks_default_and_keeps_room_for_the_rest():
    from arrc_bt.eval.tasks import load_tasks

    assert load_tasks()["occluded"].scene == FAMILY
    for seed in range(3):
        layout = load_layout(CONFIG, FAMILY, seed)
        assert {"shelf", "screwdriver", "tray", "bottle", "box"} <= set(layout.labels())
        objs = layout.objects
        assert all(clearance_mm(a, b) >= 0 for i, a in enumerate(objs) for b in objs[i + 1:])


# ------------------------------------------------------------------- findable or not, by ground truth


def test_ground_truth_says_whether_any_configured_view_can_read_the_target():
    """The paper's screwdriver: readable from an arc view, from no sweep camera. family_shelf_clutter seed 95:
    the box under the plate, readable from no configured view."""
    from arrc_bt.eval.trials import candidate_cameras, target_visible
    from arrc_bt.sim.cell import make_sim_cell

    cell = make_sim_cell(CONFIG, "occluded_screwdriver", renderer="tiny", with_robot=False)
    try:
        gt = cell.ground_truth
        sweep = np.array(_sweep_cameras())
        assert not any(gt.tag_visible_from("screwdriver", sweep))
        H = hand_eye_matrix(CONFIG.camera.hand_eye)
        arcs = np.array([(kin.fk(np.radians(q)) @ H)[:3, 3] for _, q in CONFIG.robot.scan.arc.views()])
        assert any(gt.tag_visible_from("screwdriver", arcs))
        assert all(gt.tag_visible_from("tray", sweep[:1]))                 # in the open, from above
    finally:
        cell.close()
    assert len(candidate_cameras(CONFIG)) > len(sweep)
    assert target_visible(CONFIG, "family_shelf_clutter", 95, "box") is False
