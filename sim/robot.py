"""The simulated UF850 with its parallel-jaw gripper, loaded into a PyBullet client.

Model
-----
The URDF is generated at load time from :data:`arrc_bt.kinematics.UF850_JOINTS` (the same numbers the
numpy FK/IK use, so the twin and the kinematics cannot drift), written to a unique temporary file (PyBullet
caches URDFs and meshes by file name) and deleted once loaded. Geometry is cylinders and boxes: a
housing cylinder on every joint axis and tubes along the links (upper arm 390 mm, elbow offset 150 mm,
forearm 426 mm, wrist 90 mm). Link masses are UFactory's (docs/CELL.md §1); inertias are those of each
link's bounding box. The base is fixed at ``base_xyz_m``; self-collision is off (as in PyBullet's default).

Frames and link indices (looked up by name, exposed on :class:`SimRobot`)
-------------------------------------------------------------------------
- ``flange_link`` (``link6``): the UF850 flange = ``kinematics.fk(q)``; z points out of the flange.
- ``tcp_link`` (``tcp``): a massless frame at ``config.gripper.tcp_offset_mm`` in the flange frame =
  ``kinematics.fk(q, tcp_offset_mm)``, exactly midway between the two finger pads, at the pads' centre
  height. Read link frames with ``getLinkState(..., computeForwardKinematics=True)[4:6]`` (the URDF
  link frame); indices 0-1 are the centre of mass.
- ``finger_links`` (``finger_left`` on +y of the flange frame, ``finger_right`` on -y): prismatic joints
  along the flange/TCP y axis; each joint position is that finger's half of the jaw width (m), so jaw
  width = sum of the two. **The jaws close along the TCP y axis**: with ``kinematics.down_pose(xyz, yaw)``
  the fingers close along the base-frame direction ``(-sin yaw, cos yaw, 0)``.
- Gripper body (``gripper_base``): a box on the flange (0.45 kg, a Dynamixel and its housing; 70 x 130 x 85 mm
  as shipped); it leaves the eye-in-hand camera's mount (+70 mm on flange x) clear.

Fingers and pads
----------------
Every size is ``config/gripper/gripper_config.yaml`` ``geometry`` (the one source: the grasp choice and the
swept-volume check read the same numbers). Each finger is an aluminium-like plate (24 mm wide along flange x,
8 mm thick as shipped) ending at ``finger_below_tcp_mm`` past the TCP, behind a square rubber pad (24 mm, 4 mm
thick) whose inner face is the finger joint's frame. The pads carry
high lateral friction (:data:`PAD_LATERAL_FRICTION`; PyBullet multiplies the two bodies' coefficients,
so against an object with friction 0.6 the pair has 0.6 x 2.0 = 1.2), spinning and rolling friction (so a
two-point grasp resists twisting about the finger axis) and a friction anchor (no creep under sustained
load). Their contact is slightly compliant (:data:`PAD_CONTACT_STIFFNESS`), like rubber.

**Letting go.** Bullet keeps an anchored contact point, with the normal it had when it was made, for as long as
its friction stays inside the cone; the normal is in the world frame and does not turn with the hand (and a
point that moves with both bodies is never dropped, anchored or not). After the wrist turned ~170 degrees with
a bottle held at its neck, the kept points pointed the wrong way: when the jaws opened, the solver pulled the
pads back into the neck and the fingers stayed at the neck's width under the full motor force (issue 13). A
real pad lets go as the jaws open, so an opening command renews the pads' contacts
(:meth:`arrc_bt.sim.ports.SimGripper.command`); ``tests/test_release_pinch.py`` turns the wrist with a held
neck and opens.

Gripper mapping (``config/gripper/gripper_config.yaml``)
---------------------------------------------------------
- width: ``stroke_mm`` [closed, open]; commands outside are clamped into it.
- speed: SDK units x ``sdk_speed_to_mm_s`` = jaw-width speed (mm/s); force: SDK units x ``sdk_force_to_n``
  = the most each finger pushes with (N). Both capped by ``config.robot.limits.gripper_max_speed/force``.
- load: the mean finger motor force / ``sdk_force_to_n`` (SDK units). Closing on nothing reads ~0;
  squeezing an object reads ~ the commanded force. ``load >= config.gripper.grasp_min_load`` with a width
  above ~2 mm means "holding something".

Arm
---
:class:`arrc_bt.sim.ports.SimArm` follows one joint setpoint per control tick (interpolated over the tick)
with POSITION_CONTROL under the torques in :data:`JOINT_MAX_TORQUE_NM`. Joint speed above the rated
:data:`JOINT_MAX_VELOCITY_RAD_S` faults the arm, and so does a joint more than 2° behind its target (a
collision): ``arm.fault()`` then says why and the arm holds until ``arm.clear_fault()``.
``SimRobot.apply_controls()`` must be called before every physics step
(``PhysicsStepper.before_step(robot.apply_controls)`` does it).
"""

from __future__ import annotations

import math
import os
import tempfile
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from arrc_bt import kinematics as kin
from arrc_bt.config import Config
from arrc_bt.config.gripper import GripperGeometry
from arrc_bt.sim.ports import DEFAULT_GAINS, PHYSICS_HZ, JointReadings, MotorGains, SimArm, SimClock, SimGripper

#: Rated joint speed of the UF850 (URDF velocity limit; the published spec says 180 deg/s).
JOINT_MAX_VELOCITY_RAD_S = 3.14
#: Motor torque limits (N m) per joint: enough to hold a 5 kg payload at full reach with margin.
JOINT_MAX_TORQUE_NM = (200.0, 200.0, 120.0, 40.0, 40.0, 25.0)
#: Joint viscous damping (N m s/rad) in the URDF, a stand-in for gearbox losses.
JOINT_DAMPING = 0.5

#: Tube radius (m) of each link's geometry, base first.
LINK_RADIUS_M = (0.07, 0.065, 0.055, 0.048, 0.042, 0.042, 0.038)
#: Housing cylinder length (m) along each joint axis.
HOUSING_LENGTH_M = (0.12, 0.15, 0.13, 0.10, 0.10, 0.06)

GRIPPER_BODY_MASS_KG = 0.45
FINGER_MASS_KG = 0.05

#: The coupling between the fingers is far stiffer than any grip force.
FINGER_COUPLING_MAX_FORCE_N = 1000.0

PAD_LATERAL_FRICTION = 2.0
PAD_SPINNING_FRICTION = 0.02
PAD_ROLLING_FRICTION = 0.0005
PAD_CONTACT_STIFFNESS = 3.0e4             # N/m
PAD_CONTACT_DAMPING = 3.0e2               # N s/m


@dataclass
class SimRobot:
    """The loaded robot: PyBullet ids plus the Arm and Gripper ports over it.

    Attributes:
        client: PyBullet client id.
        body_id: the robot's multibody id.
        arm_joints: the six arm joint indices (J1..J6).
        flange_link: link index of the flange frame (``link6``).
        tcp_link: link index of the TCP frame.
        finger_links: link (= joint) indices of the left (+y) and right (-y) fingers.
        gripper_link: link index of the gripper body.
        arm, gripper: the ports.
    """

    client: int
    body_id: int
    arm_joints: tuple[int, ...]
    flange_link: int
    tcp_link: int | None
    finger_links: tuple[int, int]
    gripper_link: int
    arm: SimArm
    gripper: SimGripper
    tcp_offset_mm: tuple[float, float, float]
    readings: JointReadings | None = None   # shared once per step: :meth:`share_readings`

    def reset_joints(self, q_rad: Sequence[float], gripper_width_mm: float | None = None) -> None:
        """Teleport the arm (and optionally the jaws) with zero velocity: for scene setup only.

        Raises:
            ValueError: ``q_rad`` is not 6 angles inside the joint limits.
        """
        q = np.asarray(q_rad, dtype=float).reshape(-1)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"reset_joints: expected 6 finite joint angles, got {q.tolist()}")
        lim = kin.JOINT_LIMITS_RAD
        bad = [i for i in range(6) if not lim[i, 0] <= q[i] <= lim[i, 1]]
        if bad:
            i = bad[0]
            raise ValueError(f"reset_joints: J{i + 1} = {q[i]:.4f} rad outside [{lim[i, 0]:.4f}, {lim[i, 1]:.4f}]")
        for j, v in zip(self.arm_joints, q):
            pb.resetJointState(self.body_id, j, float(v), 0.0, physicsClientId=self.client)
        if self.readings is not None:
            self.readings.forget()
        self.arm._reset(q)
        if gripper_width_mm is not None:
            self.gripper._reset(gripper_width_mm)

    def apply_controls(self) -> None:
        """Send this physics step's motor commands (arm interpolation, gripper ramp). Call before each step.

        The eight joints are read in one call (this runs at the physics rate).
        """
        if self.readings is not None:
            states = self.readings.read()
        else:
            states = pb.getJointStates(self.body_id, (*self.arm_joints, *self.finger_links),
                                       physicsClientId=self.client)
        self.arm.apply(states[:6])
        self.gripper.apply(states[6:])

    def share_readings(self, clock: SimClock) -> None:
        """Read the eight joints once per physics step (``clock``'s), for the ports and the motor commands alike
        (:class:`~sim.ports.JointReadings`): the monitor, the trace and the executor each read them every tick."""
        readings = JointReadings(self.client, self.body_id, (*self.arm_joints, *self.finger_links), clock)
        self.readings = readings
        self.arm._read = lambda: readings.read()[:6]
        self.gripper._read = lambda: readings.read()[6:]
        self.gripper._on_reset = readings.forget

    def link_pose_mm(self, link: int) -> np.ndarray:
        """4x4 pose (mm) of a link's URDF frame in the world (= robot base frame when the base is at 0)."""
        s = pb.getLinkState(self.body_id, link, computeForwardKinematics=True, physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = np.array(pb.getMatrixFromQuaternion(s[5])).reshape(3, 3)
        T[:3, 3] = np.array(s[4]) * 1000.0
        return T

    def tcp_pose_mm(self) -> np.ndarray:
        """The TCP frame's pose (mm) as PyBullet has it (compare with ``kinematics.fk``)."""
        assert self.tcp_link is not None
        return self.link_pose_mm(self.tcp_link)

    def pad_centres_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (mm) of the centre of each pad's inner face (the finger frames' origins)."""
        return (self.link_pose_mm(self.finger_links[0])[:3, 3], self.link_pose_mm(self.finger_links[1])[:3, 3])


# ------------------------------------------------------------------------------------------ URDF text


def _f(v: Sequence[float]) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def _rpy_z_to(d: np.ndarray) -> tuple[float, float, float]:
    """rpy that turns a cylinder's z axis onto direction ``d``."""
    d = d / np.linalg.norm(d)
    if abs(d[2]) > 1 - 1e-12:
        return (0.0, 0.0, 0.0) if d[2] > 0 else (math.pi, 0.0, 0.0)
    pitch = math.acos(d[2])
    yaw = math.atan2(d[1], d[0])
    return (0.0, pitch, yaw)


def _geom(shape: str, origin_xyz: Sequence[float], origin_rpy: Sequence[float], rgba: str) -> str:
    org = f'<origin xyz="{_f(origin_xyz)}" rpy="{_f(origin_rpy)}"/>'
    return (f"<visual>{org}<geometry>{shape}</geometry><material name=\"m{uuid.uuid4().hex[:8]}\">"
            f"<color rgba=\"{rgba}\"/></material></visual>"
            f"<collision>{org}<geometry>{shape}</geometry></collision>")


def _cyl(r: float, length: float) -> str:
    return f'<cylinder radius="{r:.6g}" length="{length:.6g}"/>'


def _box(size: Sequence[float]) -> str:
    return f'<box size="{_f(size)}"/>'


def _inertial(mass: float, lo: np.ndarray, hi: np.ndarray) -> str:
    com = (lo + hi) / 2
    d = np.maximum(hi - lo, 1e-3)
    ixx = mass / 12 * (d[1] ** 2 + d[2] ** 2)
    iyy = mass / 12 * (d[0] ** 2 + d[2] ** 2)
    izz = mass / 12 * (d[0] ** 2 + d[1] ** 2)
    return (f'<inertial><origin xyz="{_f(com)}" rpy="0 0 0"/><mass value="{mass:.6g}"/>'
            f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>')


def _arm_link(i: int) -> str:
    """Link i (0 = base, 1..6 = link1..link6) in its own frame: joint housing plus tubes to the next joint."""
    r = LINK_RADIUS_M[i]
    parts: list[str] = []
    pts = [np.zeros(3)]
    grey, white = "0.75 0.75 0.78 1", "0.93 0.93 0.93 1"
    if i == 0:
        top = kin.UF850_JOINTS[0].origin_xyz_m[2] - HOUSING_LENGTH_M[0] / 2
        parts.append(_geom(_cyl(r, top), (0, 0, top / 2), (0, 0, 0), grey))
        pts += [np.array([r, r, top]), np.array([-r, -r, 0.0])]
        mass = kin.UF850_BASE_MASS_KG
    else:
        j = kin.UF850_JOINTS[i - 1]
        hl = HOUSING_LENGTH_M[i - 1]
        parts.append(_geom(_cyl(r * 1.05, hl), (0, 0, 0), (0, 0, 0), white))
        pts += [np.array([r, r, hl / 2]), np.array([-r, -r, -hl / 2])]
        mass = j.child_mass_kg
        if i < 6:
            # Tubes to the next joint's origin, one axis at a time (x, then y, then z): for the UF850 this
            # draws the upper arm, the elbow offset + forearm, and the wrist.
            nxt = np.array(kin.UF850_JOINTS[i].origin_xyz_m)
            p = np.zeros(3)
            for ax in range(3):
                if abs(nxt[ax]) < 1e-9:
                    continue
                q = p.copy()
                q[ax] = nxt[ax]
                seg = q - p
                parts.append(_geom(_cyl(r * 0.9, float(np.linalg.norm(seg))), (p + q) / 2, _rpy_z_to(seg), grey))
                pts += [q + r, q - r]
                p = q
        else:
            # Flange disc.
            parts.append(_geom(_cyl(r, 0.01), (0, 0, 0.005), (0, 0, 0), grey))
    P = np.array(pts)
    inertial = _inertial(mass, P.min(axis=0), P.max(axis=0))
    name = "base_link" if i == 0 else f"link{i}"
    return f'<link name="{name}">{inertial}{"".join(parts)}</link>'


def _finger_link(name: str, tip_z: float, top_z: float, geometry: GripperGeometry) -> str:
    """A finger in its joint frame: origin at the centre of the pad's inner face, +y away from the centre."""
    pw = ph = geometry.pad_width_mm / 1000.0
    pt, fw, ft = geometry.pad_thickness_mm / 1000.0, pw, geometry.plate_thickness_mm / 1000.0
    dark, black = "0.25 0.25 0.28 1", "0.05 0.05 0.05 1"
    pad = _geom(_box((pw, pt, ph)), (0, pt / 2, 0), (0, 0, 0), black)
    plate_len = tip_z - top_z
    plate = _geom(_box((fw, ft, plate_len)), (0, pt + ft / 2, (tip_z + top_z) / 2), (0, 0, 0), dark)
    lo = np.array([-fw / 2, 0.0, top_z])
    hi = np.array([fw / 2, pt + ft, tip_z])
    return f'<link name="{name}">{_inertial(FINGER_MASS_KG, lo, hi)}{pad}{plate}</link>'


def urdf_text(tcp_offset_mm: Sequence[float], stroke_mm: Sequence[float], max_jaw_speed_mm_s: float,
              max_finger_force_n: float, geometry: GripperGeometry, finger_below_tcp_mm: float) -> str:
    """The robot's URDF: UF850 from the kinematics table, gripper body, two fingers and the TCP frame."""
    tcp = np.asarray(tcp_offset_mm, dtype=float) / 1000.0
    body_m = tuple(v / 1000.0 for v in geometry.body_size_mm)
    gx, gy, gz = body_m
    pad_h = geometry.pad_width_mm / 1000.0
    tip_z = finger_below_tcp_mm / 1000.0               # finger frame z (tool direction) of the tip
    top_z = gz - tcp[2]                               # the gripper body's bottom face, in the finger frame
    if top_z >= -pad_h / 2:
        raise ValueError(f"tcp_offset_mm z = {tcp_offset_mm[2]} mm is too short for the gripper body "
                         f"({gz * 1000:.0f} mm) and pads ({pad_h * 1000:.0f} mm)")
    parts = ['<?xml version="1.0"?>', '<robot name="uf850_arrc">']
    parts += [_arm_link(i) for i in range(7)]
    for i, j in enumerate(kin.UF850_JOINTS):
        parent = "base_link" if i == 0 else f"link{i}"
        parts.append(
            f'<joint name="{j.name}" type="revolute"><parent link="{parent}"/><child link="link{i + 1}"/>'
            f'<origin xyz="{_f(j.origin_xyz_m)}" rpy="{_f(j.origin_rpy)}"/><axis xyz="0 0 1"/>'
            f'<limit lower="{j.lower:.9g}" upper="{j.upper:.9g}" effort="{JOINT_MAX_TORQUE_NM[i]}" '
            f'velocity="{JOINT_MAX_VELOCITY_RAD_S}"/><dynamics damping="{JOINT_DAMPING}" friction="0"/></joint>')
    body = _geom(_box(body_m), (0, 0, gz / 2), (0, 0, 0), "0.2 0.2 0.22 1")
    lo, hi = np.array([-gx / 2, -gy / 2, 0.0]), np.array([gx / 2, gy / 2, gz])
    parts.append(f'<link name="gripper_base">{_inertial(GRIPPER_BODY_MASS_KG, lo, hi)}{body}</link>')
    parts.append('<joint name="gripper_mount" type="fixed"><parent link="link6"/><child link="gripper_base"/>'
                 '<origin xyz="0 0 0" rpy="0 0 0"/></joint>')
    half_open = stroke_mm[1] / 2000.0
    half_closed = stroke_mm[0] / 2000.0
    for name, yaw in (("finger_left", 0.0), ("finger_right", math.pi)):
        parts.append(_finger_link(name, tip_z, top_z, geometry))
        parts.append(
            f'<joint name="{name}_joint" type="prismatic"><parent link="gripper_base"/><child link="{name}"/>'
            f'<origin xyz="{_f(tcp)}" rpy="0 0 {yaw:.9g}"/><axis xyz="0 1 0"/>'
            f'<limit lower="{half_closed:.9g}" upper="{half_open:.9g}" effort="{max_finger_force_n:.6g}" '
            f'velocity="{max_jaw_speed_mm_s / 2000.0:.6g}"/><dynamics damping="0.1" friction="0"/></joint>')
    parts.append('<link name="tcp"><inertial><origin xyz="0 0 0"/><mass value="0.001"/>'
                 '<inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/></inertial></link>')
    parts.append(f'<joint name="tcp_joint" type="fixed"><parent link="link6"/><child link="tcp"/>'
                 f'<origin xyz="{_f(tcp)}" rpy="0 0 0"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


# ------------------------------------------------------------------------------------------------ load


def load_robot(client: int, config: Config, base_xyz_m: Sequence[float] = (0.0, 0.0, 0.0),
               physics_hz: float = PHYSICS_HZ, gains: MotorGains = DEFAULT_GAINS) -> SimRobot:
    """Generate the URDF, load it into ``client`` with a fixed base and build the ports over it.

    The arm is left at the home joints of ``config.robot.poses`` with the jaws fully open.

    Args:
        client: PyBullet physics client id.
        config: the cell configuration (gripper mapping, TCP offset, caps, control rate, home pose).
        base_xyz_m: where the robot base sits in the world.
        physics_hz: the physics rate the caller steps at.
        gains: the motors' gains per second (``motors`` of ``config/physics.yaml``).

    Returns:
        A :class:`SimRobot`.
    """
    g = config.gripper
    lim = config.robot.limits
    text = urdf_text(g.tcp_offset_mm, g.stroke_mm, lim.gripper_max_speed * g.sdk_speed_to_mm_s,
                     lim.gripper_max_force * g.sdk_force_to_n, g.geometry, g.finger_below_tcp_mm)
    tmpdir = Path(tempfile.mkdtemp(prefix="arrc_uf850_"))
    path = tmpdir / f"uf850_{uuid.uuid4().hex}.urdf"
    path.write_text(text, encoding="utf-8")
    try:
        body = pb.loadURDF(str(path), basePosition=list(base_xyz_m), useFixedBase=True,
                           flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    finally:
        path.unlink(missing_ok=True)
        os.rmdir(tmpdir)
    joints, links = _joint_and_link_indices(client, body)
    arm_joints = tuple(joints[j.name] for j in kin.UF850_JOINTS)
    fingers = (joints["finger_left_joint"], joints["finger_right_joint"])
    # Disable the default velocity motors PyBullet puts on every joint; our controllers drive them.
    for j in (*arm_joints, *fingers):
        pb.setJointMotorControl2(body, j, pb.VELOCITY_CONTROL, force=0.0, physicsClientId=client)
    _rig_fingers(client, body, fingers, gains.per_step(gains.finger_coupling_erp_per_s, physics_hz))
    home = np.radians(config.robot.poses.home_joints_deg)
    for j, v in zip(arm_joints, home):
        pb.resetJointState(body, j, float(v), 0.0, physicsClientId=client)
    for f in fingers:
        pb.resetJointState(body, f, g.stroke_mm[1] / 2000.0, 0.0, physicsClientId=client)
    arm = SimArm(client, body, arm_joints, kin.JOINT_LIMITS_RAD, JOINT_MAX_VELOCITY_RAD_S, JOINT_MAX_TORQUE_NM,
                 config.robot.control.period_s, physics_hz, gains)
    gripper = SimGripper(client, body, fingers, g, lim, physics_hz, gains)
    return SimRobot(client=client, body_id=body, arm_joints=arm_joints, flange_link=links["link6"],
                    tcp_link=links["tcp"], finger_links=fingers, gripper_link=links["gripper_base"], arm=arm,
                    gripper=gripper, tcp_offset_mm=tuple(float(v) for v in g.tcp_offset_mm))


def _joint_and_link_indices(client: int, body: int) -> tuple[dict[str, int], dict[str, int]]:
    """Joint index by joint name and by child link name (a link's index is that of the joint above it)."""
    joints: dict[str, int] = {}
    links: dict[str, int] = {}
    for j in range(pb.getNumJoints(body, physicsClientId=client)):
        info = pb.getJointInfo(body, j, physicsClientId=client)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
    return joints, links


def _rig_fingers(client: int, body: int, fingers: tuple[int, int], coupling_erp: float) -> None:
    """Rubber pads on both fingers, and the rack and pinion that makes the two move as mirror images
    (``coupling_erp``: the share of the two fingers' mismatch the gear removes per step)."""
    for f in fingers:
        pb.changeDynamics(body, f, lateralFriction=PAD_LATERAL_FRICTION, spinningFriction=PAD_SPINNING_FRICTION,
                          rollingFriction=PAD_ROLLING_FRICTION, frictionAnchor=True,
                          contactStiffness=PAD_CONTACT_STIFFNESS, contactDamping=PAD_CONTACT_DAMPING,
                          physicsClientId=client)
    gear = pb.createConstraint(body, fingers[0], body, fingers[1], pb.JOINT_GEAR, [0, 1, 0], [0, 0, 0], [0, 0, 0],
                               physicsClientId=client)
    pb.changeConstraint(gear, gearRatio=-1.0, maxForce=FINGER_COUPLING_MAX_FORCE_N, erp=coupling_erp,
                    physicsClientId=client)
