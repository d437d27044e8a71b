"""Fault injection (sim/faults.py): each fault at its stated rate, reproducible from the trial seed.

The wrapped ports here are minimal stand-ins for the twin's: the wrappers' own logic is what is tested; the
camera-dropout record test in test_eval_conditions.py runs the real twin.
"""

from __future__ import annotations

import numpy as np
import pytest

from arrc_bt.ports import Frame, GripperState, Intrinsics
from arrc_bt.sim.faults import SLIP_AFTER_S, SLIP_FORCE_SDK, Faults, check_faults


class Clock:
    t = 0.0

    def now(self):
        return self.t


class Camera:
    def capture(self):
        return Frame(np.full((4, 4, 3), 200, np.uint8), np.ones((4, 4), np.float32),
                     Intrinsics(4, 4, 1, 1, 2, 2), stamp=1.0)


class Gripper:
    def __init__(self):
        self.width, self.load, self.commands = 85.0, 0.0, []

    def command(self, width_mm, speed, force):
        self.commands.append((width_mm, speed, force))

    def state(self):
        return GripperState(self.width, self.load, moving=False)

    def emergency_open(self):
        pass


class Arm:
    def __init__(self):
        self.sent = 0

    def joint_positions(self):
        return np.zeros(6)

    def command_joints(self, q):
        self.sent += 1

    def fault(self):
        return None

    def stop(self):
        pass

    def clear_fault(self):
        pass


def _drops(seed, rate, n=200):
    f = Faults([("camera-dropout", rate)], seed, Clock().now)
    _, _, cam = f.wrap(Arm(), Gripper(), Camera())
    return [bool(cam.capture().color.max() == 0) for _ in range(n)]


def test_camera_dropout_rate_and_seed():
    a, b, c = _drops(7, 0.3), _drops(7, 0.3), _drops(8, 0.3)
    assert a == b and a != c                                # the seed decides, reproducibly
    assert 0.2 < sum(a) / len(a) < 0.4
    assert not any(_drops(7, 0.0)) and all(_drops(7, 1.0))


def test_gripper_slip_drops_the_force_after_a_grasp():
    clock = Clock()
    f = Faults([("gripper-slip", 1.0)], 3, clock.now)
    inner = Gripper()
    _, grip, _ = f.wrap(Arm(), inner, Camera())
    grip.command(10.0, 100, 45)                            # close on an object: jaws stop at 36 mm, squeezing
    inner.width, inner.load = 36.0, 45.0
    for t in np.arange(0.0, SLIP_AFTER_S + 0.1, 0.01):
        clock.t = float(t)
        f.on_step()
    assert inner.commands[-1] == (10.0, 100, SLIP_FORCE_SDK)
    assert f.report()["grasps_slipped"] == 1


def test_gripper_closing_on_nothing_does_not_slip():
    clock = Clock()
    f = Faults([("gripper-slip", 1.0)], 3, clock.now)
    inner = Gripper()
    _, grip, _ = f.wrap(Arm(), inner, Camera())
    grip.command(10.0, 100, 45)
    inner.width, inner.load = 10.0, 0.0
    for t in np.arange(0.0, 3.0, 0.05):
        clock.t = float(t)
        f.on_step()
    assert len(inner.commands) == 1 and f.report()["grasps_slipped"] == 0


def test_arm_fault_refuses_motion_until_cleared():
    clock = Clock()
    f = Faults([("arm-fault", 1.0)], 11, clock.now)
    inner = Arm()
    arm, _, _ = f.wrap(inner, Gripper(), Camera())
    at = arm.at
    assert at is not None and Faults([("arm-fault", 1.0)], 11, clock.now).wrap(Arm(), None, None)[0].at == at
    arm.command_joints(np.zeros(6))
    clock.t = at + 0.01
    assert "injected controller fault" in arm.fault()
    arm.command_joints(np.zeros(6))
    assert inner.sent == 1
    arm.clear_fault()
    assert arm.fault() is None
    arm.command_joints(np.zeros(6))
    assert inner.sent == 2
    assert Faults([("arm-fault", 0.0)], 11, clock.now).wrap(Arm(), None, None)[0].at is None


def test_unknown_faults_and_rates_are_refused():
    with pytest.raises(ValueError, match="unknown fault 'melt'"):
        check_faults([("melt", 0.1)])
    with pytest.raises(ValueError, match=r"rate 1\.5 outside"):
        check_faults([("arm-fault", 1.5)])
