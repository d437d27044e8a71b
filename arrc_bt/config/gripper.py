"""``config/gripper/gripper_config.yaml``: the gripper's stroke and SDK scales, its servo, and the grasp
monitor's detection thresholds.

The grasp monitor's slip and empty thresholds are checked against the stroke they are measured on.
"""

from __future__ import annotations

from dataclasses import dataclass

from arrc_bt.config.loader import _non_negative, _positive


@dataclass(frozen=True)
class GraspMonitorSettings:
    """Detection parameters of the grasp monitor (``grasp_monitor:`` in the gripper config).

    Not safety limits (the force cap and the grasp load are): they decide how soon a grasp is judged.

    Attributes:
        settle_s: the jaws must be still this long after closing before the grasp is judged.
        stall_s: jaws reported moving with no width change for this long is a stall.
        timeout_s: a close that has not settled after this long is a stall.
        slip_mm: while holding, the jaws closing by more than this means the object slipped.
        empty_mm: jaws within this of fully closed hold nothing.
        width_deadband_mm: a width change smaller than this is sensor noise, not jaw motion (stall detection).
        slip_load_fraction: while holding, a load below this fraction of ``grasp_min_load`` means a slip.
    """

    settle_s: float
    stall_s: float
    timeout_s: float
    slip_mm: float
    empty_mm: float
    width_deadband_mm: float
    slip_load_fraction: float

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "stall_s", "timeout_s", "slip_mm", "width_deadband_mm")
        if not 0 < self.slip_load_fraction < 1:
            problems.append(("slip_load_fraction", f"must be in (0, 1), got {self.slip_load_fraction}"))
        problems += _non_negative(self, "settle_s", "empty_mm")
        if self.timeout_s <= self.settle_s:
            problems.append(("timeout_s", f"{self.timeout_s} must exceed settle_s {self.settle_s}"))
        return problems



@dataclass(frozen=True)
class ServoConfig:
    id: int
    model: str
    baudrate: int
    port: str
    position_closed: int
    position_open: int


@dataclass(frozen=True)
class GripperConfig:
    stroke_mm: tuple[float, float]
    tcp_offset_mm: tuple[float, float, float]
    finger_below_tcp_mm: float
    sdk_speed_to_mm_s: float
    sdk_force_to_n: float
    grasp_min_load: float
    servo: ServoConfig
    grasp_monitor: GraspMonitorSettings

    @property
    def max_width_mm(self) -> float:
        return self.stroke_mm[1]

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "sdk_speed_to_mm_s", "sdk_force_to_n", "grasp_min_load")
        problems += _non_negative(self, "finger_below_tcp_mm")
        lo, hi = self.stroke_mm
        if not 0 <= lo < hi:
            problems.append(("stroke_mm", f"needs 0 <= closed < open, got [{lo}, {hi}]"))
        for key in ("slip_mm", "empty_mm"):
            if getattr(self.grasp_monitor, key) >= hi - lo:
                problems.append((f"grasp_monitor.{key}", f"{getattr(self.grasp_monitor, key)} is not below the "
                                                         f"stroke {hi - lo:g} mm"))
        return problems
