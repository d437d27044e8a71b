"""The simulated UF850 and gripper: kinematics agreement, setpoint following, gripper readings, and
grasp-lift-transport of a box, a bottle and a screwdriver held by friction alone (no constraints to the
object). The objects here are this test's own bodies; the cell's real ones live in config/objects.yaml.
Physics runs at the shipped rate and motor gains (config/physics.yaml), as the cell's does."""

import math

import numpy as np
import pybullet as pb
import pytest

from arrc_bt import kinematics as kin
from arrc_bt import ports
from arrc_bt.config import load_config
from arrc_bt.sim.physics import load_physics
from arrc_bt.sim.ports import PhysicsStepper, SimClock
from arrc_bt.sim.robot import load_robot

pytestmark = pytest.mark.sim

CFG = load_config()
PHYSICS = load_physics(CFG.root)
RATE = PHYSICS.rate_hz
TCP = CFG.gripper.tcp_offset_mm
HOME = np.radians(CFG.robot.poses.home_joints_deg)
PERIOD = CFG.robot.control.period_s
OPEN = CFG.gripper.stroke_mm[1]
TABLE_TOP_M = 0.04   # the cell's table top sits 40 mm above the robot base


class Rig:
    """One DIRECT client with the robot and a table, shared by the whole module."""

    def __init__(self):
        self.c = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, -9.81, physicsClientId=self.c)
        self.robot = load_robot(self.c, CFG, physics_hz=RATE, gains=PHYSICS.motors)
        self.stepper = PhysicsStepper(self.c, physics_hz=RATE)
        self.stepper.before_step(self.robot.apply_controls)
        half = [0.35, 0.45, 0.02]
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=self.c)
        self.table = pb.createMultiBody(0, shape, basePosition=[0.45, 0.0, TABLE_TOP_M - half[2]],
                                        physicsClientId=self.c)
        pb.changeDynamics(self.table, -1, lateralFriction=0.5, physicsClientId=self.c)
        self.bodies: list[int] = []

    def reset(self, q=HOME, width=OPEN):
        for b in self.bodies:
            pb.removeBody(b, physicsClientId=self.c)
        self.bodies.clear()
        self.robot.arm.clear_fault()
        self.robot.reset_joints(q, width)

    def body(self, shapes, mass, xyz_m, yaw, friction=0.6):
        """A rigid body from (geom, kwargs, frame_xyz, frame_rpy) primitives; its frame is its COM."""
        kw = {"shapeTypes": [], "halfExtents": [], "radii": [], "lengths": [], "collisionFramePositions": [],
              "collisionFrameOrientations": []}
        for geom, size, xyz, rpy in shapes:
            kw["shapeTypes"].append(geom)
            kw["halfExtents"].append(size if geom == pb.GEOM_BOX else [0, 0, 0])
            kw["radii"].append(size[0] if geom == pb.GEOM_CYLINDER else 0)
            kw["lengths"].append(size[1] if geom == pb.GEOM_CYLINDER else 0)
            kw["collisionFramePositions"].append(xyz)
            kw["collisionFrameOrientations"].append(pb.getQuaternionFromEuler(rpy))
        shape = pb.createCollisionShapeArray(physicsClientId=self.c, **kw)
        b = pb.createMultiBody(mass, shape, basePosition=xyz_m, baseOrientation=pb.getQuaternionFromEuler(
            [0, 0, yaw]), physicsClientId=self.c)
        pb.changeDynamics(b, -1, lateralFriction=friction, spinningFriction=0.001, rollingFriction=0.001,
                          physicsClientId=self.c)
        self.bodies.append(b)
        return b

    def pose_mm(self, b):
        p, o = pb.getBasePositionAndOrientation(b, physicsClientId=self.c)
        T = np.eye(4)
        T[:3, :3] = np.array(pb.getMatrixFromQuaternion(o)).reshape(3, 3)
        T[:3, 3] = np.array(p) * 1000
        return T

    def tick(self, n=1):
        for _ in range(n):
            self.stepper.advance(PERIOD)

    def move_tcp(self, target, speed_mm_s=100.0, stop_at=None):
        """Straight-line TCP move by IK-interpolated joint setpoints at the control rate, cosine-shaped.

        ``stop_at`` (0..1): halt the arm abruptly (``arm.stop()``) at that fraction of the move.
        """
        arm = self.robot.arm
        q = arm.setpoint()
        T0 = kin.fk(q, TCP)
        dist = float(np.linalg.norm(target[:3, 3] - T0[:3, 3]))
        w = kin.rotation_log(target[:3, :3] @ T0[:3, :3].T)
        n = max(math.ceil(max(dist / speed_mm_s, math.degrees(np.linalg.norm(w)) / 30.0, 0.2) / PERIOD), 1)
        for k in range(1, n + 1):
            s = 0.5 - 0.5 * math.cos(math.pi * k / n)
            T = np.eye(4)
            T[:3, 3] = T0[:3, 3] + s * (target[:3, 3] - T0[:3, 3])
            T[:3, :3] = _axis_angle(w * s) @ T0[:3, :3]
            res = kin.ik(T, q, TCP)
            assert res.ok, res.reason
            q = res.q
            arm.command_joints(q)
            self.tick()
            assert arm.fault() is None, arm.fault()
            if stop_at is not None and k >= stop_at * n:
                arm.stop()
                self.tick(25)
                return
        self.tick(10)

    def close(self, force=50.0, speed=200.0, max_ticks=100):
        g = self.robot.gripper
        g.command(0.0, speed, force)
        self.tick(3)
        for _ in range(max_ticks):
            if not g.state().moving:
                break
            self.tick()
        self.tick(5)
        return g.state()

    def contact_links(self, b):
        pts = pb.getContactPoints(self.robot.body_id, b, physicsClientId=self.c)
        return {p[3] for p in pts}


def _axis_angle(w):
    a = float(np.linalg.norm(w))
    if a < 1e-12:
        return np.eye(3)
    k = w / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


@pytest.fixture(scope="module")
def rig():
    r = Rig()
    yield r
    pb.disconnect(r.c)


def test_robot_implements_the_ports_and_refuses_bad_resets(rig):
    assert isinstance(rig.robot.arm, ports.Arm)
    assert isinstance(rig.robot.gripper, ports.Gripper)
    bad = HOME.copy()
    bad[2] = 1.0  # J3 upper limit is 0.0611 rad
    with pytest.raises(ValueError, match="J3"):
        rig.robot.reset_joints(bad)
    with pytest.raises(ValueError, match="6 finite"):
        rig.robot.reset_joints([0.0, 0.0])


# --------------------------------------------------------------------------------------- kinematics


def test_fk_agrees_with_pybullet_flange_and_tcp_frames(rig):
    rng = np.random.default_rng(7)
    lim = kin.JOINT_LIMITS_RAD
    for _ in range(30):
        q = rng.uniform(np.maximum(lim[:, 0], -math.pi), np.minimum(lim[:, 1], math.pi))
        rig.robot.reset_joints(q)
        for link, offset in ((rig.robot.flange_link, (0, 0, 0)), (rig.robot.tcp_link, TCP)):
            T_pb = rig.robot.link_pose_mm(link)
            T_fk = kin.fk(q, offset)
            assert np.linalg.norm(T_pb[:3, 3] - T_fk[:3, 3]) < 0.1
            assert kin.rotation_angle_deg(T_pb[:3, :3], T_fk[:3, :3]) < 0.01


def test_geometric_tcp_is_midway_between_the_pads(rig):
    for width in (0.0, 30.0, OPEN):
        rig.reset(q=np.array([0.4, 0.3, -0.9, 0.5, -0.7, 0.2]), width=width)
        left, right = rig.robot.pad_centres_mm()
        tcp = rig.robot.tcp_pose_mm()
        assert np.linalg.norm((left + right) / 2 - tcp[:3, 3]) < 0.1
        assert abs(np.linalg.norm(left - right) - width) < 0.1
        # The jaws close along the TCP y axis.
        axis = (left - right) / max(np.linalg.norm(left - right), 1e-9)
        if width > 0:
            assert abs(axis @ tcp[:3, 1]) > 0.9999
        assert rig.robot.gripper.state().width_mm == pytest.approx(width, abs=0.1)


# ---------------------------------------------------------------------------------------------- arm


def test_arm_follows_joint_setpoints_at_the_control_rate(rig):
    rig.reset()
    arm = rig.robot.arm
    clock = rig.stepper.clock
    amp = np.radians([25.0, 12.0, 15.0, 30.0, 20.0, 40.0])
    freq = 0.5  # Hz: smooth start, peak joint speed pi*0.5*40 deg = 63 deg/s

    def traj(t):
        return HOME + amp * 0.5 * (1 - np.cos(2 * math.pi * freq * max(t - t0, 0.0)))

    t0 = clock.now()
    worst = 0.0
    for _ in range(int(2.0 / PERIOD)):
        q = traj(clock.now())
        arm.command_joints(q)
        rig.tick()
        # Servo mode interpolates towards the newest setpoint over one period: it runs one period behind,
        # plus up to one physics step when a tick holds one step fewer (e.g. 50 Hz at 240 Hz: 4.8 steps a tick).
        err = np.abs(arm.joint_positions() - traj(clock.now() - PERIOD))
        worst = max(worst, float(np.max(err)))
    assert arm.fault() is None
    peak_speed_deg_s = float(np.max(np.degrees(amp))) * math.pi * freq
    assert math.degrees(worst) < peak_speed_deg_s / RATE + 0.05
    rig.tick(25)
    assert np.max(np.abs(arm.joint_positions() - q)) < math.radians(0.01)


def test_arm_holds_its_pose_against_gravity(rig):
    q = np.array([0.0, 1.2, -0.6, 0.0, 0.5, 0.0])  # stretched out: the worst gravity load on J2/J3
    rig.reset(q=q)
    rig.tick(100)
    assert np.max(np.abs(rig.robot.arm.joint_positions() - q)) < math.radians(0.05)
    assert rig.robot.arm.fault() is None


def test_arm_faults_instead_of_following_bad_setpoints(rig):
    rig.reset()
    arm = rig.robot.arm
    q = HOME.copy()
    q[2] = 0.5  # above J3's upper limit of 0.0611 rad
    arm.command_joints(q)
    assert arm.fault() is not None and "J3" in arm.fault() and "limit" in arm.fault()
    rig.tick(10)
    assert np.max(np.abs(arm.joint_positions() - HOME)) < 1e-3
    arm.clear_fault()
    q = HOME.copy()
    q[0] += 0.3  # 0.3 rad in one 20 ms tick = 15 rad/s
    arm.command_joints(q)
    assert arm.fault() is not None and "speed" in arm.fault() and "J1" in arm.fault()
    arm.command_joints(HOME)  # refused while faulted
    rig.tick(10)
    assert np.max(np.abs(arm.joint_positions() - HOME)) < 1e-3
    arm.clear_fault()
    assert arm.fault() is None


def test_arm_faults_when_driven_into_an_obstacle_and_stops_pushing(rig):
    rig.reset()
    arm = rig.robot.arm
    tcp0 = kin.fk(HOME, TCP)[:3, 3]
    # A fixed block whose top is 80 mm under the TCP (66 mm under the finger tips), then drive 150 mm down.
    top = tcp0[2] - 80.0
    rig.body([(pb.GEOM_BOX, [0.1, 0.1, 0.02], [0, 0, 0], [0, 0, 0])], 0.0,
             [tcp0[0] / 1000, tcp0[1] / 1000, (top - 20.0) / 1000], 0.0)
    q = HOME.copy()
    for k in range(1, int(3.0 / PERIOD)):
        res = kin.ik(kin.down_pose(tcp0 - [0, 0, min(50.0 * k * PERIOD, 150.0)]), q, TCP)
        q = res.q
        arm.command_joints(q)
        rig.tick()
        if arm.fault():
            break
    assert arm.fault() is not None and "collision" in arm.fault()
    rig.tick(30)
    z = rig.robot.tcp_pose_mm()[2, 3]
    # Stopped at the block: the finger tips (14 mm below the TCP) on its top, not pushed through it.
    assert top + 5.0 < z < top + 30.0
    assert np.max(np.abs(arm.joint_velocities())) < 1e-2


# ------------------------------------------------------------------------------------------ gripper


def test_gripper_closes_on_nothing_to_zero_width_with_no_load(rig):
    rig.reset()
    g = rig.robot.gripper
    speed = 150.0  # SDK units
    g.command(0.0, speed, 60.0)
    rig.tick(5)
    w1 = g.state()
    rig.tick(10)
    w2 = g.state()
    assert w1.moving and w2.moving
    # Steady closing speed = SDK speed x sdk_speed_to_mm_s.
    jaw_speed = (w1.width_mm - w2.width_mm) / (10 * PERIOD)
    assert jaw_speed == pytest.approx(speed * CFG.gripper.sdk_speed_to_mm_s, rel=0.05)
    st = rig.close(force=60.0, speed=speed)
    assert st.width_mm < 0.5
    assert st.load < CFG.gripper.grasp_min_load / 5
    assert not st.moving and st.fault is None
    g.emergency_open()
    rig.tick(int(1.0 / PERIOD))
    assert g.state().width_mm > OPEN - 0.5


@pytest.mark.parametrize("rpy_deg", [(90.0, 0.0, 0.0), (135.0, 30.0, 0.0), (180.0, 0.0, 45.0)])
def test_empty_jaws_read_no_load_in_any_orientation(rig, rpy_deg):
    # Finger weight must not look like a held object, whichever way the jaw axis points.
    res = kin.ik(kin.pose((400.0, 0.0, 350.0), rpy_deg), HOME, TCP)
    assert res.ok, res.reason
    rig.reset(q=res.q)
    st = rig.close(force=60.0)
    assert st.width_mm < 0.5
    assert st.load < CFG.gripper.grasp_min_load / 2


@pytest.mark.parametrize("force", [20.0, 60.0, 100.0])
def test_gripper_load_reports_the_squeeze_on_an_object(rig, force):
    rig.reset()
    tcp = rig.robot.tcp_pose_mm()[:3, 3] / 1000
    # A fixed 40 mm block between the open jaws (mass 0 = static), aligned with the jaw axis.
    rig.body([(pb.GEOM_BOX, [0.02, 0.02, 0.02], [0, 0, 0], [0, 0, 0])], 0.0, tcp.tolist(), 0.0)
    st = rig.close(force=force)
    assert st.width_mm == pytest.approx(40.0, abs=1.0)
    assert st.load == pytest.approx(force, rel=0.1)
    assert st.load >= CFG.gripper.grasp_min_load
    assert not st.moving


def test_gripper_force_above_the_cap_is_held_to_the_cap(rig):
    rig.reset()
    tcp = rig.robot.tcp_pose_mm()[:3, 3] / 1000
    rig.body([(pb.GEOM_BOX, [0.02, 0.02, 0.02], [0, 0, 0], [0, 0, 0])], 0.0, tcp.tolist(), 0.0)
    st = rig.close(force=10 * CFG.limits.gripper_max_force)
    assert st.load == pytest.approx(CFG.limits.gripper_max_force, rel=0.1)


def test_gripper_rejects_non_numbers(rig):
    with pytest.raises(ValueError, match="width_mm"):
        rig.robot.gripper.command(float("nan"), 100, 50)
    with pytest.raises(ValueError, match="force"):
        rig.robot.gripper.command(10, 100, 0)


# ------------------------------------------------------------------------------------------- clock


def test_stepper_keeps_sim_time_exact_at_the_control_rate():
    c = pb.connect(pb.DIRECT)
    try:
        clock = SimClock(physics_hz=RATE)
        stepper = PhysicsStepper(c, clock, physics_hz=RATE)
        calls = []
        stepper.before_step(lambda: calls.append(clock.now()))
        n = sum(stepper.advance(PERIOD) for _ in range(round(CFG.robot.control.rate_hz)))
        assert n == int(RATE) and len(calls) == n
        assert clock.now() == pytest.approx(1.0, abs=1e-12)
        with pytest.raises(ValueError, match="dt"):
            stepper.advance(-0.1)
    finally:
        pb.disconnect(c)


# ----------------------------------------------------------------------------------- grasp and lift

# Test objects: (name, shapes, mass kg, COM height above the table m, grasp point in the body frame m,
# width across the jaws mm). Shapes are (geom, size, frame xyz, frame rpy); GEOM_CYLINDER size = (r, len).
_R_HANDLE = 0.016
OBJECTS = {
    "box": ([(pb.GEOM_BOX, [0.025, 0.025, 0.05], [0, 0, 0], [0, 0, 0])], 0.2, 0.05, (0, 0, 0.01), 50.0),
    "bottle": ([(pb.GEOM_CYLINDER, (0.03, 0.18), [0, 0, 0], [0, 0, 0])], 0.35, 0.09, (0, 0, 0.03), 60.0),
    # Handle (32 mm x 100 mm) and shaft (7 mm x 110 mm) along body x, lying flat; frame at the COM.
    "screwdriver": ([(pb.GEOM_CYLINDER, (_R_HANDLE, 0.10), [-0.035, 0, 0], [0, math.pi / 2, 0]),
                     (pb.GEOM_CYLINDER, (0.0035, 0.11), [0.070, 0, 0], [0, math.pi / 2, 0])],
                    0.12, _R_HANDLE, (-0.005, 0, 0), 32.0),
}


def _placements(seed, n):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(0.33, 0.58), rng.uniform(-0.22, 0.22), rng.uniform(-math.pi, math.pi),
             rng.uniform(-6.0, 6.0, 2)) for _ in range(n)]


CASES = [(name, *p) for i, name in enumerate(OBJECTS) for p in _placements(100 + i, 3)]


@pytest.mark.parametrize(("name", "x", "y", "yaw", "aim_error_mm"), CASES,
                         ids=[f"{c[0]}-{i % 3}" for i, c in enumerate(CASES)])
def test_grasp_lift_and_transport_by_friction_alone(rig, name, x, y, yaw, aim_error_mm):
    shapes, mass, com_h, grasp_local, width = OBJECTS[name]
    rig.reset()
    obj = rig.body(shapes, mass, [x, y, TABLE_TOP_M + com_h], yaw)
    rig.tick(10)
    T_obj = rig.pose_mm(obj)
    grasp = (T_obj @ np.array([*np.array(grasp_local) * 1000, 1.0]))[:3]
    # Jaws close along the TCP y axis: turn the TCP so that it is the object's y axis, and aim a few mm off
    # (perception is never exact); mod 180 deg keeps the wrist near home.
    gyaw = (math.degrees(yaw) + 90.0) % 180.0 - 90.0
    aim = grasp + np.array([*aim_error_mm, 0.0])
    rig.move_tcp(kin.down_pose(aim + np.array([0, 0, 120.0]), gyaw))
    rig.move_tcp(kin.down_pose(aim, gyaw), speed_mm_s=60.0)
    st = rig.close(force=50.0)
    assert st.width_mm == pytest.approx(width, abs=2.0)
    assert st.load >= CFG.gripper.grasp_min_load
    z0 = rig.pose_mm(obj)[2, 3]

    rig.move_tcp(kin.down_pose(aim + np.array([0, 0, 150.0]), gyaw))
    # 300 mm sideways, towards the middle of the table, with an abrupt stop half way, then the rest.
    dy = -300.0 if aim[1] > 0 else 300.0
    rig.move_tcp(kin.down_pose(aim + np.array([0, dy / 2, 150.0]), gyaw), speed_mm_s=150.0, stop_at=0.5)
    rig.move_tcp(kin.down_pose(aim + np.array([0, dy, 150.0]), gyaw), speed_mm_s=150.0)
    rig.tick(int(1.0 / PERIOD))

    T_obj = rig.pose_mm(obj)
    held = (T_obj @ np.array([*np.array(grasp_local) * 1000, 1.0]))[:3]
    tcp = rig.robot.tcp_pose_mm()
    assert T_obj[2, 3] - z0 == pytest.approx(150.0, abs=5.0), "object slipped or dropped"
    local = tcp[:3, :3].T @ (held - tcp[:3, 3])
    assert abs(local[1]) < 2.0, f"not centred between the jaws: {local}"
    assert np.linalg.norm(local) < 12.0, f"grasp point moved in the hand: {local}"
    assert rig.contact_links(obj) >= set(rig.robot.finger_links)
    st = rig.robot.gripper.state()
    assert st.width_mm == pytest.approx(width, abs=2.0)
    assert st.load >= CFG.gripper.grasp_min_load
