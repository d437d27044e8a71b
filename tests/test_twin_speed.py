"""The twin's pure-speed levers change no number a run sees (docs/SPEED.md, "The twin and the cold start").

- One joint reading per physics step (``sim.ports.JointReadings``): every port reads what a fresh
  ``getJointStates`` gives, also right after a teleport, and PyBullet is asked once per step.
- Motor commands only when they change: the arm and jaws move bit for bit as when commanded every step.
- The AprilTag decode table built for the corrected bits ``max_hamming`` accepts: the detections that pass
  the gate are pupil-apriltags' own, to the bit, and a 2-bit error is still found when 2 bits are accepted.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
from pupil_apriltags import Detector

from arrc_bt import tags
from arrc_bt.config import PerceptionOptions, load_config
from arrc_bt.perception import SafeDetector, make_detector
from arrc_bt.sim.physics import load_physics
from arrc_bt.sim.ports import PhysicsStepper, SimClock
from arrc_bt.sim.robot import load_robot

# ---------------------------------------------------------------------------------------- the robot


@pytest.fixture(scope="module")
def config():
    return load_config()


def _robot(config, share: bool, resend: bool = False):
    """A robot alone in a DIRECT client at the configured physics rate; ``resend`` commands every step."""
    physics = load_physics(config.root)
    c = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    stepper = PhysicsStepper(c, SimClock(physics_hz=physics.rate_hz), physics.rate_hz)
    robot = load_robot(c, config, physics_hz=physics.rate_hz, gains=physics.motors)
    if share:
        robot.share_readings(stepper.clock)
    stepper.before_step(robot.apply_controls)
    if resend:
        def forget_sent() -> None:
            robot.arm._sent, robot.gripper._sent = (None, None), None
        stepper.before_step(forget_sent)
    return c, stepper, robot


def _drive(stepper, robot, config) -> list[tuple]:
    """A joint move with a jaw close, a hold, a teleport and a second move; the joint states at every tick."""
    home = np.radians(config.robot.poses.home_joints_deg)
    ticks = round(config.robot.control.rate_hz * 0.6)
    out = []
    for k in range(3 * ticks):
        if k < ticks:
            robot.arm.command_joints(home + np.radians([0.15 * k, -0.1 * k, 0.05 * k, 0.0, 0.1 * k, -0.2 * k]))
        if k == 5:
            robot.gripper.command(40.0, 300, 200)
        if k == 2 * ticks:
            robot.reset_joints(home, gripper_width_mm=60.0)
        if k > 2 * ticks:
            robot.arm.command_joints(home + np.radians([0.1 * (k - 2 * ticks), 0, 0, 0, 0, 0]))
        stepper.advance(config.robot.control.period_s)
        out.append((tuple(robot.arm.joint_positions()), tuple(robot.arm.joint_velocities()),
                    robot.gripper.width_mm(), robot.gripper.state()))
    return out


def test_shared_readings_and_skipped_commands_move_the_robot_bit_for_bit(config):
    c0, s0, r0 = _robot(config, share=False, resend=True)     # every step: a fresh read, a fresh command
    c1, s1, r1 = _robot(config, share=True)                   # the levers
    try:
        assert _drive(s1, r1, config) == _drive(s0, r0, config)
    finally:
        pb.disconnect(c0)
        pb.disconnect(c1)


def test_one_joint_read_per_step_and_a_fresh_one_after_a_teleport(config, monkeypatch):
    c, stepper, robot = _robot(config, share=True)
    try:
        stepper.step(3)
        calls = []
        real = pb.getJointStates
        monkeypatch.setattr(pb, "getJointStates", lambda *a, **k: calls.append(1) or real(*a, **k))
        for _ in range(4):
            robot.arm.joint_positions(), robot.arm.joint_velocities(), robot.gripper.width_mm()
            robot.gripper.state()
        assert len(calls) == 1                                   # four ticks' worth of reads, one step: one call
        stepper.step(2)
        assert len(calls) == 2     # the first step's motor command reuses that reading, the second reads anew
        q = np.radians(config.robot.poses.home_joints_deg) + np.radians([5.0, -3.0, 2.0, 0.0, 4.0, 1.0])
        robot.arm.joint_positions(), robot.gripper.width_mm()
        robot.reset_joints(q)                                    # between two steps: the cache must not answer
        fresh = real(robot.body_id, robot.arm_joints, physicsClientId=c)
        assert robot.arm.joint_positions().tolist() == [s[0] for s in fresh]
        robot.gripper._reset(30.0)                               # the jaws alone (a scene's reset)
        assert robot.gripper.width_mm() == pytest.approx(30.0, abs=1e-9)
    finally:
        pb.disconnect(c)


# ------------------------------------------------------------------------------------- the detector


def _flipped(tag_id: int, modules: list[tuple[int, int]]) -> np.ndarray:
    bits = np.array(tags.tag_bits(tag_id))
    for r, c in modules:
        bits[r, c] = 255 - bits[r, c]
    return np.pad(np.kron(bits, np.ones((8, 8), np.uint8)), 40, constant_values=255)


def _gated(detections, max_hamming: int = 1) -> list[tuple]:
    return sorted((d.tag_id, d.hamming, d.decision_margin, d.center.tolist(), d.corners.tolist())
                  for d in detections if d.hamming <= max_hamming)


@pytest.fixture(scope="module")
def pupil():
    return Detector(families=tags.FAMILY, quad_decimate=1.0)


@pytest.fixture(scope="module")
def data_modules(pupil):
    """Modules of tag 7 whose flip pupil decodes as tag 7 with one corrected bit (its data bits)."""
    out = [(r, c) for r in range(9) for c in range(9)
           if [(d.tag_id, d.hamming) for d in pupil.detect(_flipped(7, [(r, c)]))] == [(7, 1)]]
    assert len(out) >= 20
    return out


def test_one_bit_table_keeps_every_accepted_detection(pupil, data_modules):
    ours = SafeDetector(families=tags.FAMILY, quad_decimate=1.0, corrected_bits=1)
    two_bit = data_modules[0], data_modules[-1]
    images = [_flipped(7, []), _flipped(7, [data_modules[3]]), _flipped(7, list(two_bit))]
    scene = np.full((300, 620), 128, np.uint8)                      # three tags, one with a 1-bit error
    for x, (tag_id, flips) in zip((10, 215, 420), ((0, []), (1234, [data_modules[5]]), (2114, list(two_bit)))):
        scene[10:10 + 152, x:x + 152] = _flipped(tag_id, flips)
    images.append(scene)
    rng = np.random.default_rng(3)
    images.append(np.clip(scene + rng.normal(0, 12, scene.shape), 0, 255).astype(np.uint8))
    for img in images:
        assert _gated(ours.detect(img)) == _gated(pupil.detect(img))
    # The difference is real: pupil's table reads the 2-bit error, ours does not (the gate drops it anyway).
    assert [(d.tag_id, d.hamming) for d in pupil.detect(images[2])] == [(7, 2)]
    assert ours.detect(images[2]) == []


def test_make_detector_builds_the_table_max_hamming_needs(data_modules):
    img = _flipped(7, [data_modules[0], data_modules[-1]])
    assert make_detector(PerceptionOptions(quad_decimate=1.0, max_hamming=1)).detect(img) == []
    found = make_detector(PerceptionOptions(quad_decimate=1.0, max_hamming=2)).detect(img)
    assert [(d.tag_id, d.hamming) for d in found] == [(7, 2)]


def test_detector_refuses_a_bad_table_or_family():
    with pytest.raises(ValueError, match="corrected_bits"):
        SafeDetector(families=tags.FAMILY, corrected_bits=3)
    with pytest.raises(ValueError, match="unknown tag family"):
        SafeDetector(families="tag99h1")
