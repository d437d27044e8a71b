"""Normal operation, or the "safety caps off" evaluation ablation (simulation only).

**Safety caps off** (:class:`SafetyMode`) loosens the *rate* caps (TCP speed, acceleration, jerk, joint speed
and acceleration, gripper speed and force) to the UF850's published hardware figures and stops the monitor
from reporting rate-cap violations. It never touches the *geometric* fence (workspace box, floor, single
move, joint limits, IK), because the ablation measures what the rate caps cost and buy; without the fence a
bad plan drives the simulated arm through the table and the episode says nothing about caps. It is refused
on a hardware cell and announced at WARNING level.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

from arrc_bt.config import Config
from arrc_bt.motion import MotionCaps

if TYPE_CHECKING:
    from arrc_bt.ports import Cell

log = logging.getLogger(__name__)


class SafetyModeError(RuntimeError):
    """The safety-caps-off ablation was asked for where it is not allowed (hardware)."""


# ------------------------------------------------------------------------------------------- the mode


@dataclass(frozen=True)
class HardwareSpec:
    """What the UF850 and its gripper can physically do (UFactory's published figures).

    These are NOT safety limits: they are the ceiling the "caps off" ablation loosens the caps to. There is
    no config key for them (``config/robot.yaml`` holds only the enforced caps); jerk has no published figure
    and is derived with the config's own jerk/acc ratio.
    """

    tcp_speed_mm_s: float = 1000.0
    tcp_acc_mm_s2: float = 50000.0
    joint_speed_deg_s: float = 180.0
    joint_acc_deg_s2: float = math.degrees(10.0)     # UFactory's MoveIt config: 10 rad/s²
    gripper_speed: float = 5000.0                     # SDK units, full scale
    gripper_force: float = 100.0                      # SDK units (percent), full scale


UF850_SPEC = HardwareSpec()


@dataclass(frozen=True)
class SafetyMode:
    """Normal operation, or the "safety caps off" ablation (simulation only).

    Build it with :meth:`for_cell` when a cell is at hand: the cell knows whether it moves a real arm. The
    refusal lives in one place, construction, so no path to a caps-off mode skips it.

    Args:
        caps_off: loosen the rate caps to the hardware spec and silence rate-cap violations.
        backend: the cell's backend name (``Cell.backend``), for records and messages.
        hardware: whether the cell moves a real arm (``Cell.is_hardware``); ``caps_off`` is refused when
            True. None (a mode built from a backend name alone) assumes hardware for anything but ``"sim"``,
            the safe guess.
        spec: the hardware figures ``caps_off`` loosens the rate caps to.

    Raises:
        SafetyModeError: ``caps_off`` on hardware.
    """

    caps_off: bool = False
    backend: str = "sim"
    hardware: bool | None = None
    spec: HardwareSpec = UF850_SPEC

    def __post_init__(self) -> None:
        if self.hardware is None:
            object.__setattr__(self, "hardware", self.backend != "sim")
        if self.caps_off:
            if self.hardware:
                raise SafetyModeError(f"safety caps off is an evaluation ablation for simulation only; refused on "
                                      f"backend {self.backend!r} (a hardware cell)")
            msg = ("SAFETY CAPS OFF: TCP/joint speed, acceleration and gripper caps loosened to the UF850 hardware "
                   "spec and not monitored (simulation ablation only; the workspace fence stays on)")
            log.warning(msg)
            warnings.warn(msg, stacklevel=3)

    @classmethod
    def for_cell(cls, cell: Cell, caps_off: bool = False) -> SafetyMode:
        """The mode for a :class:`arrc_bt.ports.Cell`, trusting its ``is_hardware`` rather than its name.

        Raises:
            SafetyModeError: ``caps_off`` when ``cell.is_hardware``.
        """
        return cls(caps_off=caps_off, backend=cell.backend, hardware=cell.is_hardware)

    def motion_caps(self, config: Config) -> MotionCaps:
        caps = MotionCaps.from_config(config)
        if not self.caps_off:
            return caps
        lim = config.robot.limits
        jerk_per_acc = lim.max_tcp_jerk_mm_s3 / lim.max_tcp_acc_mm_s2
        return MotionCaps(
            tcp_speed_mm_s=self.spec.tcp_speed_mm_s, tcp_acc_mm_s2=self.spec.tcp_acc_mm_s2,
            tcp_jerk_mm_s3=self.spec.tcp_acc_mm_s2 * jerk_per_acc,
            joint_speed_rad_s=math.radians(self.spec.joint_speed_deg_s),
            joint_acc_rad_s2=math.radians(self.spec.joint_acc_deg_s2),
            joint_jerk_rad_s3=math.radians(self.spec.joint_acc_deg_s2) * jerk_per_acc,
            min_speed_mm_s=caps.min_speed_mm_s, source="hardware spec (safety caps off)")

    def gripper_caps(self, config: Config) -> tuple[float, float]:
        """(max speed, max force) in SDK units."""
        if self.caps_off:
            return self.spec.gripper_speed, self.spec.gripper_force
        return config.robot.limits.gripper_max_speed, config.robot.limits.gripper_max_force


NORMAL = SafetyMode()


def resolve_mode(mode: SafetyMode | None) -> SafetyMode:
    """``mode``, or normal operation when None (every gate and monitor takes an optional mode)."""
    return NORMAL if mode is None else mode
