"""Objects and scenes as data: strict YAML, seeded layouts, the occlusion test case, ground truth."""

import math
import shutil
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
import yaml

from arrc_bt import kinematics as kin
from arrc_bt import tags
from arrc_bt.config import DEFAULT_CONFIG_DIR, ConfigError, load_config
from arrc_bt.objects import grasp_from_tag, load_objects
from arrc_bt.perception import SafeDetector
from arrc_bt.scene import clearance_mm, load_layout
from arrc_bt.sim import show
from arrc_bt.sim.cell import make_sim_cell

CONFIG = load_config()
TCP = CONFIG.gripper.tcp_offset_mm
DT = CONFIG.robot.control.period_s
DETECTOR = SafeDetector(families=tags.FAMILY, quad_decimate=1.0)


def seen_tags(cell, q: np.ndarray | None = None) -> set[int]:
    if q is not None:
        cell.handles.robot.reset_joints(q)
    c = cell.camera.capture().color
    grey = (0.299 * c[..., 0] + 0.587 * c[..., 1] + 0.114 * c[..., 2]).astype(np.uint8)
    return {d.tag_id for d in DETECTOR.detect(grey)}


def sweep_configurations(step_mm: float = 45.0) -> list[np.ndarray]:
    return show.sweep_configurations(CONFIG, step_mm)


@pytest.fixture(scope="module")
def default_cell():
    c = make_sim_cell(CONFIG, "default", renderer="auto")
    yield c
    c.close()


@pytest.fixture(scope="module")
def occluded_cell():
    c = make_sim_cell(CONFIG, "occluded_screwdriver", renderer="auto")
    yield c
    c.close()


# ------------------------------------------------------------------------------------------- objects


def test_objects_file_declares_the_cell_objects():
    lib = load_objects(CONFIG.objects_file)
    for label in ("tray", "bottle", "box", "screwdriver"):
        assert label in lib and lib[label].tag is not None
    assert lib["tray"].container is not None
    assert len(lib.labels("clutter")) >= 3
    ids = [s.tag.id for s in lib.objects.values() if s.tag is not None]
    assert len(ids) == len(set(ids))
    assert lib.table.top_z_mm == pytest.approx(40.0)
    for label in ("bottle", "box", "screwdriver"):
        g = lib[label].grasp
        assert g.width_mm < CONFIG.gripper.stroke_mm[1]
        assert lib.table.top_z_mm + g.height_mm >= CONFIG.limits.workspace_mm.z[0] + 10.0


@pytest.mark.sim
def test_objects_rest_where_the_scene_puts_them(default_cell):
    gt, layout = default_cell.ground_truth, default_cell.handles.layout
    for placed in layout.objects:
        xyz, _ = gt.object_pose(placed.label)
        assert np.allclose(xyz[:2], placed.xy_mm, atol=1.0), placed.label
        assert xyz[2] == pytest.approx(layout.library.table.top_z_mm, abs=1.0)
        assert gt.tilt_deg(placed.label) < 1.0
        lin, ang = pb.getBaseVelocity(gt.body_id(placed.label), physicsClientId=default_cell.handles.client)
        assert np.linalg.norm(lin) < 0.005 and np.linalg.norm(ang) < 0.05, f"{placed.label} still moving"
        assert "table" in gt.contacts(placed.label)


@pytest.mark.sim
def test_grasp_hint_from_the_tag_matches_the_true_grasp(default_cell):
    gt = default_cell.ground_truth
    for label in ("bottle", "box", "screwdriver"):
        spec = gt.spec(label)
        true = gt.object_T(label) @ spec.grasp_in_object()
        from_tag = grasp_from_tag(spec, gt.tag_world_pose(label))
        assert np.allclose(from_tag[:3, 3], true[:3, 3], atol=2.0), label
        assert kin.rotation_angle_deg(from_tag[:3, :3], true[:3, :3]) < 0.5
        # pointing down, jaws closing across the object (TCP y = the closing line)
        assert true[2, 2] == pytest.approx(-1.0, abs=1e-6)
        tag_x = gt.tag_world_pose(label)[:3, 0]
        jaw = true[:3, 1]
        angle = math.degrees(math.atan2(jaw[1], jaw[0]) - math.atan2(tag_x[1], tag_x[0]))
        assert math.cos(math.radians(angle - spec.grasp.yaw_deg)) ** 2 == pytest.approx(1.0, abs=1e-6)


# -------------------------------------------------------------------------------------------- scenes


@pytest.mark.sim
def test_same_seed_same_scene_and_different_seeds_differ():
    a, b, c = (load_layout(CONFIG, "cluttered", s) for s in (3, 3, 4))
    assert [(o.label, o.xy_mm, o.yaw_deg) for o in a.objects] == [(o.label, o.xy_mm, o.yaw_deg) for o in b.objects]
    assert [(o.label, o.xy_mm) for o in a.objects] != [(o.label, o.xy_mm) for o in c.objects]
    # and the built scenes agree to the micrometre after settling
    poses = []
    for _ in range(2):
        cell = make_sim_cell(CONFIG, "cluttered", seed=3, renderer="tiny", with_robot=False)
        poses.append({k: cell.ground_truth.object_pose(k)[0] for k in cell.ground_truth.labels()})
        cell.close()
    assert poses[0].keys() == poses[1].keys()
    for k in poses[0]:
        np.testing.assert_allclose(poses[0][k], poses[1][k], atol=1e-3)


def test_random_layouts_keep_their_promises():
    ws = CONFIG.limits.workspace_mm
    lib = load_objects(CONFIG.objects_file)
    counts = set()
    for seed in range(25):
        layout = load_layout(CONFIG, "cluttered", seed, library=lib)
        objs = layout.objects
        counts.add(len(objs))
        assert {"tray", "bottle", "box", "screwdriver"} <= set(layout.labels())
        for i, a in enumerate(objs):
            assert all(lib.table.contains_xy(p) for p in a.footprint_xy()), (seed, a.label)
            for b in objs[i + 1:]:
                assert clearance_mm(a, b) >= 20.0 - 1e-6, (seed, a.label, b.label)
            if a.spec.grasp is not None:
                g = a.T_world_object(lib.table.top_z_mm) @ a.spec.grasp_in_object()
                assert ws.x[0] <= g[0, 3] <= ws.x[1] and ws.y[0] <= g[1, 3] <= ws.y[1]
                assert g[2, 3] >= ws.z[0] + lib.table.min_grasp_clearance_mm
    assert counts == {1 + 3 + 3, 1 + 3 + 4, 1 + 3 + 5}   # tray + 3 task objects + 3..5 clutter


def test_scan_views_are_reachable_and_look_at_the_table():
    ws = CONFIG.limits.workspace_mm
    lib = load_objects(CONFIG.objects_file)
    hand_eye = kin.pose(CONFIG.camera.hand_eye.xyz_mm, CONFIG.camera.hand_eye.rpy_deg)
    for name, joints in CONFIG.robot.scan.arc.views():
        q = np.radians(joints)
        assert np.all(q >= kin.JOINT_LIMITS_RAD[:, 0]) and np.all(q <= kin.JOINT_LIMITS_RAD[:, 1]), name
        assert ws.contains(kin.fk(q, TCP)[:3, 3], pad_mm=10.0), name
        cam = kin.fk(q) @ hand_eye
        axis, eye = cam[:3, 2], cam[:3, 3]
        assert axis[2] < -0.5, f"{name} must look down at the table"
        hit = eye + axis * (lib.table.top_z_mm - eye[2]) / axis[2]
        assert lib.table.contains_xy(hit[:2], pad_mm=60.0), f"{name} looks at {hit[:2]}, off the table"
        tilt = math.degrees(math.acos(-axis[2]))
        assert 25.0 < tilt < 60.0, f"{name} should look obliquely, not straight down ({tilt:.0f} deg)"
    assert len(sweep_configurations()) > 10


@pytest.mark.sim
def test_sweep_sees_every_tag_of_default(default_cell):
    seen = set()
    for q in sweep_configurations(step_mm=1000.0):    # the waypoints, where the sweep dwells
        seen |= seen_tags(default_cell, q)
    assert {1, 2, 3, 10} <= seen


@pytest.mark.sim
def test_sweep_cannot_read_the_occluded_screwdriver_but_an_arc_view_can(occluded_cell):
    screwdriver = occluded_cell.ground_truth.spec("screwdriver").tag.id
    sweep = [seen_tags(occluded_cell, q) for q in sweep_configurations()]
    assert not any(screwdriver in s for s in sweep)
    assert any(2 in s for s in sweep) and any(1 in s for s in sweep)  # the sweep does read the others
    arc = {name: seen_tags(occluded_cell, np.radians(j)) for name, j in CONFIG.robot.scan.arc.views()}
    assert any(screwdriver in s for s in arc.values()), arc
    assert screwdriver in arc["LEFT"]


# ------------------------------------------------------------------------------------ data, not code


def _copy_config(tmp_path: Path) -> Path:
    root = tmp_path / "config"
    shutil.copytree(DEFAULT_CONFIG_DIR, root)
    return root


def _edit(path: Path, change) -> None:
    data = yaml.safe_load(path.read_text())
    change(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def _joint_move(cell, q1: np.ndarray, seconds: float) -> None:
    q0 = cell.arm.joint_positions()
    n = int(seconds / DT)
    for i in range(1, n + 1):
        cell.arm.command_joints(q0 + (q1 - q0) * i / n)
        cell.advance(DT)


def _line(cell, goal: np.ndarray, speed_mm_s: float = 60.0) -> None:
    q = cell.arm.joint_positions()
    start = kin.fk(q, TCP)
    n = max(1, math.ceil(np.linalg.norm(goal[:3, 3] - start[:3, 3]) / (speed_mm_s * DT)))
    for i in range(1, n + 1):
        T = goal.copy()
        T[:3, 3] = start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * i / n
        r = kin.ik(T, q, TCP)
        assert r.ok, r.reason
        q = r.q
        cell.arm.command_joints(q)
        cell.advance(DT)
    for _ in range(10):
        cell.advance(DT)


@pytest.mark.sim
def test_an_object_added_only_in_yaml_appears_decodes_and_can_be_grasped(tmp_path):
    root = _copy_config(tmp_path)
    mug = {"description": "a user's mug", "role": "object", "shape": "compound",
           "parts": [{"shape": "cylinder", "size_mm": [64.0, 80.0], "xyz_mm": [0.0, 0.0, 40.0]},
                     {"shape": "box", "size_mm": [12.0, 8.0, 50.0], "xyz_mm": [38.0, 0.0, 45.0]}],
           "mass_kg": 0.2, "friction": 0.9, "colour": [0.9, 0.9, 0.2, 1.0],
           "tag": {"id": 99, "size_mm": 38.0, "part": 0, "face": "top"},
           "grasp": {"height_mm": 60.0, "yaw_deg": 90.0, "width_mm": 64.0}}
    _edit(root / "objects.yaml", lambda d: d["objects"].__setitem__("mug", mug))
    (root / "scenes" / "mine.yaml").write_text(yaml.safe_dump(
        {"description": "mine", "fixed": [{"object": "mug", "xy_mm": [390.0, -20.0], "yaw_deg": 30.0},
                                          {"object": "tray", "xy_mm": [460.0, -215.0]}]}))
    config = load_config(root)
    cell = make_sim_cell(config, "mine", renderer="auto")
    try:
        gt = cell.ground_truth
        assert gt.labels() == ["mug", "tray"]
        assert np.allclose(gt.object_pose("mug")[0][:2], [390.0, -20.0], atol=1.0)
        assert 99 in seen_tags(cell)
        # pick it up by friction alone and carry it
        grasp = gt.object_T("mug") @ gt.spec("mug").grasp_in_object()
        hover = grasp.copy()
        hover[2, 3] += 100.0
        cell.gripper.command(85.0, 300, 50)
        _joint_move(cell, kin.ik(hover, cell.arm.joint_positions(), TCP).q, 2.0)
        _line(cell, grasp)
        cell.gripper.command(0.0, 200, 60)
        for _ in range(int(1.0 / DT)):
            cell.advance(DT)
        up = grasp.copy()
        up[2, 3] += 120.0
        _line(cell, up)
        aside = up.copy()
        aside[1, 3] += 150.0
        _line(cell, aside, 100.0)
        assert gt.held("mug") and gt.lifted("mug", 100.0)
        assert cell.gripper.state().width_mm == pytest.approx(64.0, abs=3.0)
        assert cell.arm.fault() is None
    finally:
        cell.close()


def _grasp_and_lift(cell, label: str, lift_mm: float = 120.0) -> np.ndarray:
    """Open, go above the grasp hint, descend, squeeze, lift: the executor's moves, scripted."""
    gt = cell.ground_truth
    spec = gt.spec(label)
    grasp = gt.object_T(label) @ spec.grasp_in_object()
    high, hover = grasp.copy(), grasp.copy()
    high[2, 3] += 220.0
    hover[2, 3] += 100.0
    cell.gripper.command(min(spec.grasp.width_mm + 30.0, CONFIG.gripper.stroke_mm[1]), 300, 50)
    _joint_move(cell, kin.ik(high, cell.arm.joint_positions(), TCP).q, 4.0)
    _line(cell, hover, 100.0)
    _line(cell, grasp)
    cell.gripper.command(0.0, 200, 60)
    for _ in range(int(1.0 / DT)):
        cell.advance(DT)
    up = grasp.copy()
    up[2, 3] += lift_mm
    _line(cell, up)
    return up


@pytest.mark.sim
@pytest.mark.parametrize("label", ["bottle", "box", "screwdriver"])
def test_default_objects_are_held_by_friction_through_a_300_mm_transport_and_a_stop(label):
    cell = make_sim_cell(CONFIG, "default", renderer="tiny")
    try:
        gt = cell.ground_truth
        up = _grasp_and_lift(cell, label)
        towards = np.array([450.0, -120.0]) - up[:2, 3]
        goal = up.copy()
        goal[:2, 3] += 300.0 * towards / np.linalg.norm(towards)
        _line(cell, goal, 120.0)                       # full speed to a dead stop
        for _ in range(int(0.5 / DT)):
            cell.advance(DT)
        assert gt.held(label) and gt.lifted(label, 100.0), gt.contacts(label)
        assert gt.tilt_deg(label) < 5.0
        assert np.allclose(gt.object_pose(label)[0][:2], goal[:2, 3], atol=40.0)
        assert cell.gripper.state().width_mm == pytest.approx(gt.spec(label).grasp.width_mm, abs=3.0)
        assert cell.gripper.state().load >= CONFIG.gripper.grasp_min_load
        assert cell.arm.fault() is None
    finally:
        cell.close()


@pytest.mark.sim
def test_the_occluded_screwdriver_lifts_100_mm_clear_of_the_shelf():
    cell = make_sim_cell(CONFIG, "occluded_screwdriver", renderer="tiny")
    try:
        gt = cell.ground_truth
        _grasp_and_lift(cell, "screwdriver", lift_mm=100.0)
        for _ in range(int(0.5 / DT)):
            cell.advance(DT)
        assert gt.held("screwdriver") and gt.lifted("screwdriver", 90.0)
        assert "shelf" not in gt.contacts("screwdriver") and gt.tilt_deg("screwdriver") < 3.0
        assert cell.arm.fault() is None
    finally:
        cell.close()


@pytest.mark.sim
def test_ground_truth_knows_in_tray_lifted_and_contacts():
    cell = make_sim_cell(CONFIG, "default", renderer="tiny", with_robot=False)
    try:
        gt, c = cell.ground_truth, cell.handles.client
        body = gt.body_id("box")
        assert not gt.in_tray("box") and not gt.lifted("box", 20.0)
        _, orn = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        home = gt.object_pose("box")[0]
        pb.resetBasePositionAndOrientation(body, (home + np.array([0.0, 0.0, 150.0])) / 1000.0, orn, physicsClientId=c)
        cell.handles.stepper.step(1)                       # contacts are those of the last physics step
        assert gt.lifted("box", 100.0) and not gt.lifted("box", 200.0)
        assert "table" not in gt.contacts("box")
        tray = gt.object_pose("tray")[0]
        pb.resetBasePositionAndOrientation(body, (tray + np.array([30.0, 0.0, 80.0])) / 1000.0, orn, physicsClientId=c)
        cell.advance(1.5)
        assert gt.in_tray("box") and "tray" in gt.contacts("box")
        assert not gt.in_tray("bottle") and not gt.in_tray("tray")
        assert not gt.lifted("box", 20.0)
        with pytest.raises(KeyError, match="unicorn"):
            gt.object_pose("unicorn")
    finally:
        cell.close()


# ----------------------------------------------------------------------------------------- bad YAML


def _set(path_keys, value):
    def change(d):
        for k in path_keys[:-1]:
            d = d[k]
        d[path_keys[-1]] = value
    return change


BAD_OBJECTS = [
    ("unknown shape", _set(["objects", "box", "shape"], "sphere"), "objects.box.shape", "unknown shape"),
    ("tag id reused", _set(["objects", "box", "tag", "id"], 1), "objects.box.tag.id", "already used"),
    ("zero size", _set(["objects", "box", "size_mm"], [70.0, 0.0, 90.0]), "objects.box.size_mm", "> 0"),
    ("negative mass", _set(["objects", "box", "mass_kg"], -1.0), "objects.box.mass_kg", "> 0"),
    ("unknown key", _set(["objects", "box", "colour_name"], "orange"), "objects.box.colour_name", "unknown key"),
    ("tag too big", _set(["objects", "box", "tag", "size_mm"], 80.0), "objects.box.tag.size_mm", "does not fit"),
    ("bad face", _set(["objects", "box", "tag", "face"], "inside"), "objects.box.tag.face", "unknown face"),
    ("tag id off the family", _set(["objects", "box", "tag", "id"], 5000), "objects.box.tag.id", "2114"),
    ("no container", _set(["objects", "tray", "container"], None), "objects.tray.container", "container"),
]


@pytest.mark.parametrize("what,change,key,reason", BAD_OBJECTS, ids=[b[0] for b in BAD_OBJECTS])
def test_bad_objects_yaml_names_file_and_key(tmp_path, what, change, key, reason):
    root = _copy_config(tmp_path)
    _edit(root / "objects.yaml", change)
    with pytest.raises(ConfigError) as err:
        load_layout(load_config(root), "default")
    assert err.value.file.endswith("objects.yaml")
    assert any(k == key and reason in r for k, r in err.value.problems), err.value.problems


BAD_SCENES = [
    ("unknown object", _set(["fixed", 0, "object"], "unicorn"), "fixed[0].object", "unknown object"),
    ("overlap", _set(["fixed", 1, "xy_mm"], [360.0, 60.0]), "fixed[1].xy_mm", "overlaps 'bottle'"),
    ("off the table", _set(["fixed", 1, "xy_mm"], [720.0, 0.0]), "fixed[1].xy_mm", "off the table"),
    ("unknown key", _set(["fixd"], []), "fixd", "unknown key"),
    ("placed twice", _set(["fixed", 1, "object"], "bottle"), "fixed[1].object", "already placed"),
    ("out of reach", _set(["fixed", 2, "xy_mm"], [680.0, 110.0]), "fixed[2].xy_mm", "outside the workspace"),
]


@pytest.mark.parametrize("what,change,key,reason", BAD_SCENES, ids=[b[0] for b in BAD_SCENES])
def test_bad_scene_yaml_names_file_and_key(tmp_path, what, change, key, reason):
    root = _copy_config(tmp_path)
    _edit(root / "scenes" / "default.yaml", change)
    with pytest.raises(ConfigError) as err:
        load_layout(load_config(root), "default")
    assert err.value.file.endswith("default.yaml")
    assert any(k == key and reason in r for k, r in err.value.problems), err.value.problems


def test_grasp_below_the_workspace_floor_is_refused(tmp_path):
    root = _copy_config(tmp_path)
    _edit(root / "objects.yaml", _set(["table", "top_z_mm"], 10.0))   # screwdriver grasp at 34 mm < 50 + 10
    with pytest.raises(ConfigError) as err:
        load_layout(load_config(root), "default")
    assert any(k == "fixed[2].object" and "below workspace z min" in r for k, r in err.value.problems)


def test_unknown_scene_lists_the_known_ones():
    with pytest.raises(ConfigError, match=r"cluttered.*default.*occluded_screwdriver"):
        load_layout(CONFIG, "nowhere")


def test_crowded_random_scene_fails_with_scene_seed_and_object(tmp_path):
    root = _copy_config(tmp_path)
    def crowd(d):
        d["region"] = {"x_mm": [300.0, 330.0], "y_mm": [0.0, 30.0]}
        d["max_tries"] = 5

    _edit(root / "scenes" / "cluttered.yaml", crowd)
    with pytest.raises(ConfigError, match=r"seed 5: could not place"):
        load_layout(load_config(root), "cluttered", 5)


# ------------------------------------------------------------------------------------------ looking


@pytest.mark.sim
def test_scene_show_writes_pictures_and_the_object_list(tmp_path):
    import imageio.v2 as imageio

    from arrc_bt.sim.show import scene_show

    paths = scene_show(CONFIG, "default", 0, tmp_path / "out")
    assert {p.name for p in paths} == {"overview.png", "top.png", "home_color.png", "home_depth.png",
                                        "arc_views.png", "objects.txt"}
    home = imageio.imread(tmp_path / "out" / "home_color.png")
    assert home.shape == (CONFIG.camera.intrinsics.height, CONFIG.camera.intrinsics.width, 3)
    for name in ("overview.png", "top.png", "home_depth.png"):
        assert imageio.imread(tmp_path / "out" / name).std() > 10.0, name
    text = (tmp_path / "out" / "objects.txt").read_text()
    assert "tags read from home: [1, 2, 3, 10]" in text
    assert "tags read from the arc views: LEFT: [" in text
    assert imageio.imread(tmp_path / "out" / "arc_views.png").shape[1] == 3 * CONFIG.camera.intrinsics.width
    layout = load_layout(CONFIG, "default")
    rows = {line.split()[0]: line.split() for line in text.splitlines() if not line.startswith(("#", "label"))}
    assert set(rows) == set(layout.labels())
    for placed in layout.objects:
        row = rows[placed.label]
        assert int(row[2]) == placed.spec.tag.id
        assert float(row[3]) == pytest.approx(placed.xy_mm[0], abs=1.0)
        assert float(row[4]) == pytest.approx(placed.xy_mm[1], abs=1.0)


@pytest.mark.sim
def test_gui_without_a_display_runs_headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    cell = make_sim_cell(CONFIG, "default", gui=True, renderer="tiny", with_robot=False)
    try:
        assert cell.handles.renderer == "tiny"
        assert cell.camera.capture().color.std() > 10.0
    finally:
        cell.close()
