"""Letting go of a pinched neck in the twin: the library's bottle, held at its neck by friction, carried while the
wrist turns most of a turn, then the jaws open in the air. A real parallel gripper opens off the neck and the
bottle falls; in the twin, before ``SimGripper`` renewed the pads' contacts on opening, the contact points
Bullet kept from before the turn (normals fixed in the world, now pointing into the pads) held the fingers at
the neck's width under the full motor force (issue 13, seeds 110/118/126 of the pick-place-multi eval).
Physics at the shipped rate and gains (config/physics.yaml), as in the cell."""

import math

import numpy as np
import pybullet as pb
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.objects import load_objects
from arrc_bt.sim.objects import MeshDir, build_object
from arrc_bt.sim.physics import load_physics
from arrc_bt.sim.ports import PhysicsStepper
from arrc_bt.sim.robot import load_robot

pytestmark = pytest.mark.sim

CFG = load_config()
PHYSICS = load_physics(CFG.root)
PERIOD = CFG.robot.control.period_s
TCP = CFG.gripper.tcp_offset_mm
TABLE_TOP_MM = 40.0
BOTTLE = load_objects(CFG.objects_file)["bottle"]
FORCE_SDK = 40.0           # the plan's grasp force on the bottle


class Cell:
    """The robot, a table and the library's bottle standing on it, in one DIRECT client."""

    def __init__(self, xy_mm, yaw_deg):
        self.c = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, -9.81, physicsClientId=self.c)
        self.robot = load_robot(self.c, CFG, physics_hz=PHYSICS.rate_hz, gains=PHYSICS.motors)
        self.stepper = PhysicsStepper(self.c, physics_hz=PHYSICS.rate_hz)
        self.stepper.before_step(self.robot.apply_controls)
        half = [0.35, 0.45, 0.02]
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=self.c)
        pb.createMultiBody(0, shape, basePosition=[0.45, 0.0, TABLE_TOP_MM / 1000 - half[2]], physicsClientId=self.c)
        self.meshes = MeshDir()
        T = np.eye(4)
        T[:3, :3] = _rot_z(math.radians(yaw_deg))
        T[:3, 3] = [xy_mm[0], xy_mm[1], TABLE_TOP_MM]
        self.bottle = build_object(self.c, "bottle", BOTTLE, T, self.meshes).body_id

    def close(self):
        pb.disconnect(self.c)
        self.meshes.cleanup()

    def tick(self, n=1):
        for _ in range(n):
            self.stepper.advance(PERIOD)

    def move(self, xyz, yaw_deg, speed_mm_s):
        """Straight TCP move, top-down, by IK setpoints at the control rate (the wrist turning with it)."""
        arm = self.robot.arm
        q = arm.setpoint()
        T0 = kin.fk(q, TCP)
        yaw0 = math.degrees(math.atan2(T0[1, 0], T0[0, 0]))
        d = np.asarray(xyz, float) - T0[:3, 3]
        turn = (yaw_deg - yaw0 + 180.0) % 360.0 - 180.0
        n = max(math.ceil(max(np.linalg.norm(d) / speed_mm_s, abs(turn) / 25.0, 0.2) / PERIOD), 1)
        for k in range(1, n + 1):
            s = 0.5 - 0.5 * math.cos(math.pi * k / n)
            res = kin.ik(kin.down_pose(T0[:3, 3] + s * d, yaw0 + s * turn), q, TCP)
            assert res.ok, res.reason
            q = res.q
            arm.command_joints(q)
            self.tick()
            assert arm.fault() is None, arm.fault()
        self.tick(10)

    def bottle_z_mm(self):
        return pb.getBasePositionAndOrientation(self.bottle, physicsClientId=self.c)[0][2] * 1000.0


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("turn_deg", [-165.0, 165.0, -180.0])   # each held the jaws shut before the fix
def test_jaws_open_off_a_neck_held_through_a_wrist_turn(turn_deg):
    cell = Cell((300.0, -30.0), 17.0)
    try:
        cell.tick(20)
        rest_z = cell.bottle_z_mm()
        pos = np.array(pb.getBasePositionAndOrientation(cell.bottle, physicsClientId=cell.c)[0]) * 1000.0
        neck = np.array([pos[0], pos[1], TABLE_TOP_MM + BOTTLE.grasp.height_mm])   # the bottle stands upright
        yaw = 17.0 + 90.0 - 180.0          # jaws across the neck
        g = cell.robot.gripper
        cell.move(neck + np.array([0, 0, 100]), yaw, 100.0)
        cell.move(neck, yaw, 40.0)
        g.command(0.0, 150.0, FORCE_SDK)
        cell.tick(60)
        held = g.state()
        assert held.width_mm == pytest.approx(BOTTLE.grasp.width_mm, abs=1.5)
        assert held.load >= CFG.gripper.grasp_min_load
        cell.move(neck + np.array([0, 0, 200]), yaw, 50.0)
        for k in range(1, 10):                              # carried sideways while the wrist turns
            cell.move(neck + np.array([0, -20.0 * k, 200]), yaw + turn_deg * k / 9, 60.0)
        cell.move(neck + np.array([0, -180.0, 60]), yaw + turn_deg, 40.0)
        assert cell.bottle_z_mm() > rest_z + 40.0, "the bottle was not carried"
        assert g.state().load >= CFG.gripper.grasp_min_load, "the bottle slipped in the hand"

        release = BOTTLE.grasp.width_mm + 2 * 4.0           # just wide enough, as the planner writes it
        g.command(release, 200.0, FORCE_SDK)
        cell.tick(int(0.5 / PERIOD))
        st = g.state()
        assert st.width_mm == pytest.approx(release, abs=1.0), f"the jaws stopped at {st.width_mm:.1f} mm"
        assert st.load < CFG.gripper.grasp_min_load
        assert cell.bottle_z_mm() < rest_z + 5.0, "the bottle stayed in the hand"
    finally:
        cell.close()
