"""Motions are shaped ``control.joint_speed_headroom`` below each joint's speed cap; requests are still checked
against the cap itself. Shaped at the cap exactly, the emulated cell's J6 read 31.5 deg/s under load (one late
reading's catch-up over the monitor's 0.1 s window): over the cap by the whole measurement tolerance."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import ConfigError, load_config
from arrc_bt.motion import MotionError, plan_joint, plan_linear

CONFIG = load_config()
OFFSET = CONFIG.gripper.tcp_offset_mm
CAP = math.radians(CONFIG.robot.limits.max_joint_speed_deg_s)
SHAPED = CAP * (1.0 - CONFIG.robot.control.joint_speed_headroom)
DT = 0.004


def peak_joint_speed(traj) -> np.ndarray:
    ts = np.arange(0.0, traj.duration + DT / 2, DT)
    Q = np.array([traj.joints_at(float(t)) for t in ts])
    return np.abs(np.diff(Q, axis=0)).max(axis=0) / DT


def test_the_shipped_headroom_is_what_keeps_a_catch_up_under_the_cap():
    tol = CONFIG.robot.limits.measurement_tolerance
    assert CONFIG.robot.control.joint_speed_headroom > 0
    assert (1 + tol) * (1 - CONFIG.robot.control.joint_speed_headroom) <= 1.0    # 31.5 deg/s read as <= 30


def test_a_wrist_turn_that_binds_j6_is_shaped_under_the_cap():
    q0 = kin.ik(kin.down_pose((400.0, 50.0, 250.0), 15.0), np.radians(CONFIG.robot.poses.home_joints_deg), OFFSET).q
    traj = plan_linear(q0, kin.down_pose((400.0, 50.0, 250.0), -140.0), CONFIG)
    assert traj.info.binding == "joint_speed"
    peak = peak_joint_speed(traj)
    assert peak[5] <= SHAPED * 1.002                       # J6, the joint that binds
    assert peak[5] >= SHAPED * 0.97                        # and no slower than the headroom asks
    assert traj.info.peak_joint_speed_rad_s <= SHAPED * 1.002


def test_a_joint_move_at_the_cap_is_accepted_and_shaped_under_it():
    q0 = np.radians(CONFIG.robot.poses.home_joints_deg)
    q1 = q0 + np.radians([40.0, 0.0, 0.0, 0.0, 0.0, 60.0])
    for speed in (None, CONFIG.robot.limits.max_joint_speed_deg_s):
        traj = plan_joint(q0, q1, CONFIG, speed_deg_s=speed)
        assert peak_joint_speed(traj).max() <= SHAPED * 1.002
        assert traj.info.binding == "joint_speed"
    slower = plan_joint(q0, q1, CONFIG, speed_deg_s=10.0)                        # below the shaped cap: as asked
    assert peak_joint_speed(slower).max() == pytest.approx(math.radians(10.0), rel=0.01)
    with pytest.raises(MotionError, match="exceeds max_joint_speed_deg_s"):
        plan_joint(q0, q1, CONFIG, speed_deg_s=CONFIG.robot.limits.max_joint_speed_deg_s + 1)


def test_a_headroom_out_of_range_is_a_config_error(tmp_path: Path):
    folder = tmp_path / "config"
    shutil.copytree(CONFIG.root, folder)
    path = folder / "robot.yaml"
    text = path.read_text(encoding="utf-8")
    assert "  joint_speed_headroom: 0.05\n" in text
    path.write_text(text.replace("  joint_speed_headroom: 0.05\n", "  joint_speed_headroom: 0.5\n"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"control.joint_speed_headroom: must be in \[0, 0.2\], got 0.5"):
        load_config(folder)
