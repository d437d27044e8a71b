"""The twin's physics rate and motor gains come from ``config/physics.yaml``, and the motors respond alike at
any rate: the gains are per second of sim time, divided by the rate for PyBullet (whose position control
asks for gain x error / step, so one gain per step would be a softer motor at a lower rate)."""

from __future__ import annotations

import shutil

import numpy as np
import pybullet as pb
import pytest

from arrc_bt.backends import BackendError
from arrc_bt.config import ConfigError, load_config
from arrc_bt.sim.cell import make_sim_cell
from arrc_bt.sim.physics import load_physics
from arrc_bt.sim.ports import PHYSICS_HZ, MotorGains, PhysicsStepper, SimClock
from arrc_bt.sim.robot import load_robot

pytestmark = pytest.mark.sim

CFG = load_config()
PERIOD = CFG.robot.control.period_s


def _response(rate_hz: float, gains: MotorGains) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles (deg, from the start) and jaw widths (mm) at each of 40 control ticks: the arm ramped
    for 10 ticks then held, the jaws closing on nothing."""
    c = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        robot = load_robot(c, CFG, physics_hz=rate_hz, gains=gains)
        stepper = PhysicsStepper(c, physics_hz=rate_hz)
        stepper.before_step(robot.apply_controls)
        q0 = robot.arm.joint_positions()
        q, arm, jaw = q0.copy(), [], []
        robot.gripper.command(0.0, 150.0, 60.0)
        for k in range(40):
            if k < 10:
                q = q + np.radians([2.5, 1.5, 1.5, 2.5, 2.5, 2.5])
            robot.arm.command_joints(q)
            stepper.advance(PERIOD)
            assert robot.arm.fault() is None
            arm.append(np.degrees(robot.arm.joint_positions() - q0))
            jaw.append(robot.gripper.state().width_mm)
        return np.array(arm), np.array(jaw)
    finally:
        pb.disconnect(c)


def test_the_arm_and_fingers_respond_alike_at_120_and_240_hz():
    arm240, jaw240 = _response(240.0, MotorGains())
    arm120, jaw120 = _response(120.0, MotorGains())
    assert np.abs(arm120 - arm240).max() < 0.5 and np.abs(jaw120 - jaw240).max() < 0.5
    # The same gains per step (half the per-second gains at 120 Hz) make softer motors: that is what the
    # per-second gains correct.
    arm_soft, jaw_soft = _response(120.0, MotorGains(36.0, 24.0, 24.0))
    assert np.abs(arm_soft - arm240).max() > 1.0 and np.abs(jaw_soft - jaw240).max() > 1.0


def test_the_clock_counts_steps_of_the_physics_rate():
    c = pb.connect(pb.DIRECT)
    try:
        stepper = PhysicsStepper(c, physics_hz=120.0)
        assert sum(stepper.advance(PERIOD) for _ in range(60)) == 120
        assert stepper.clock.now() == pytest.approx(1.0, abs=1e-12)
        with pytest.raises(ValueError, match="clock counts steps"):
            PhysicsStepper(c, SimClock(physics_hz=PHYSICS_HZ), physics_hz=120.0)
    finally:
        pb.disconnect(c)


def test_the_rate_and_gains_are_read_from_physics_yaml_and_bad_values_are_refused(tmp_path):
    root = tmp_path / "config"
    shutil.copytree(CFG.root, root)
    file = root / "physics.yaml"
    file.write_text("rate_hz: 180\nmotors: {arm_position_per_s: 60}\n")
    settings = load_physics(root)
    assert settings.rate_hz == 180.0 and settings.motors == MotorGains(arm_position_per_s=60.0)
    cell = make_sim_cell(load_config(root), "default", renderer="tiny", with_robot=False)
    try:
        assert cell.handles.stepper.dt == pytest.approx(1 / 180) and cell.clock.now() == pytest.approx(0.5)
    finally:
        cell.close()
    file.unlink()
    assert load_physics(root).rate_hz == PHYSICS_HZ and load_physics(root).motors == MotorGains()
    for text, key, said in (("rate_hz: 50\n", "rate_hz", "50 Hz is outside [100, 1000]"),
                            ("motors: {finger_position_per_s: 0}\n", "motors.finger_position_per_s", "outside"),
                            ("rate_hz: 120\nmotors: {arm_position_per_s: 150}\n", "motors.arm_position_per_s",
                             "more than one step's whole error"),
                            ("motors: {arm_gain: 1}\n", "motors.arm_gain", "unknown")):
        file.write_text(text)
        with pytest.raises(ConfigError) as err:
            make_sim_cell(load_config(root), "default", renderer="tiny", with_robot=False)
        line = str(err.value)
        assert "physics.yaml" in line and f": {key}:" in line and said in line, line
    # A control rate that does not divide the physics rate is refused before anything is built.
    file.write_text("rate_hz: 150\n")
    with pytest.raises(BackendError, match=r"control rate 60 Hz: physics steps at 150 Hz \(physics.yaml rate_hz\)"):
        make_sim_cell(load_config(root), "default", renderer="tiny", with_robot=False)
