"""The gripper: commands refused outside the caps, and a grasp classified from the gripper's state.

:func:`check_gripper_command` refuses (never clamps) a width outside the stroke or a speed or force above the
caps. :class:`GraspMonitor` turns the gripper's state over time into a :class:`GraspOutcome`.
"""

from __future__ import annotations

import math

from arrc_bt.config import Config, GraspMonitorSettings
from arrc_bt.ports import GripperState
from arrc_bt.safety.gates import Refusal
from arrc_bt.safety.modes import SafetyMode, resolve_mode


def check_gripper_command(width_mm: float, speed: float, force: float, config: Config,
                          mode: SafetyMode | None = None) -> None:
    """Refuse (never clamp) a gripper command outside the stroke or above the speed/force caps.

    Raises:
        Refusal: naming the limit, e.g. ``gripper force 120.0 exceeds gripper_max_force 100.0``.
    """
    max_speed, max_force = resolve_mode(mode).gripper_caps(config)
    lo, hi = config.gripper.stroke_mm
    for name, v in (("width", width_mm), ("speed", speed), ("force", force)):
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise Refusal(f"gripper {name} {v!r} is not a finite number", limit=f"gripper_{name}")
    if not lo <= width_mm <= hi:
        raise Refusal(f"gripper width {width_mm:.1f} mm is outside the stroke [{lo:.1f}, {hi:.1f}] mm",
                      limit="stroke_mm", value=float(width_mm), limit_value=hi if width_mm > hi else lo)
    if speed <= 0 or speed > max_speed:
        raise Refusal(f"gripper speed {speed:.1f} exceeds gripper_max_speed {max_speed:.1f}" if speed > 0 else
                      f"gripper speed {speed:.1f} must be > 0", limit="gripper_max_speed", value=float(speed),
                      limit_value=max_speed)
    if force <= 0 or force > max_force:
        raise Refusal(f"gripper force {force:.1f} exceeds gripper_max_force {max_force:.1f}" if force > 0 else
                      f"gripper force {force:.1f} must be > 0", limit="gripper_max_force", value=float(force),
                      limit_value=max_force)


class GraspOutcome:
    PENDING = "pending"          # still closing / settling
    HOLDING = "holding"          # an object is held (load above grasp_min_load, jaws stopped on it)
    NOTHING = "nothing"          # closed without finding anything
    SLIPPED = "slipped"          # was holding, then lost load or the jaws closed further
    OVERLOAD = "overload"        # load above the force cap: emergency open
    STALL = "stall"              # commanded motion not progressing: emergency open
    FAULT = "fault"              # the gripper reports a fault: emergency open

    EMERGENCY = frozenset({OVERLOAD, STALL, FAULT})


class GraspMonitor:
    """Classify a grasp from the gripper's state over time (call :meth:`update` every tick).

    After :meth:`start` (a close command was sent), the jaws must stop moving and stay still for
    ``settle_s``; then a load at or above ``config.gripper.grasp_min_load`` with the jaws short of closed
    means HOLDING, otherwise NOTHING. Jaws the gripper still reports "moving" whose width has not changed for
    ``stall_s`` (or after ``timeout_s`` in all) are judged by width and load too: loaded short of closed is
    HOLDING (a servo squeezing at its force limit never arrives at its goal), closed is NOTHING, and unloaded
    short of closed is STALL. While HOLDING, the load falling below half the threshold or the jaws closing
    by more than ``slip_mm`` means SLIPPED. A load above the force cap (with tolerance) is OVERLOAD, a
    gripper fault is FAULT; those two and STALL need :attr:`emergency_open`.

    The detection parameters (``settle_s``, ``stall_s``, ``timeout_s``, ``slip_mm``, ``empty_mm``, the width
    change that counts as motion and the load fraction that counts as a slip) are not safety limits: they come
    from ``config.gripper.grasp_monitor`` (:class:`~arrc_bt.config.GraspMonitorSettings`), or from ``settings``
    when given. The thresholds that are limits (force cap, grasp load) always come from the config.
    """

    def __init__(self, config: Config, settings: GraspMonitorSettings | None = None, mode: SafetyMode | None = None):
        self.config, self.mode = config, resolve_mode(mode)
        self.settings = settings or config.gripper.grasp_monitor
        self.outcome = GraspOutcome.PENDING
        self._t0 = 0.0
        self._still_since: float | None = None
        self._last_width: float | None = None
        self._last_change = 0.0
        self._grasp_width = 0.0
        self.started = False

    @classmethod
    def from_config(cls, config: Config, mode: SafetyMode | None = None) -> GraspMonitor:
        """The monitor with the detection parameters of ``grasp_monitor:`` in the gripper config."""
        return cls(config, mode=mode)

    def start(self, now: float) -> None:
        self.outcome, self._t0, self._still_since = GraspOutcome.PENDING, now, None
        self._last_width, self._last_change, self.started = None, now, True

    @property
    def emergency_open(self) -> bool:
        return self.outcome in GraspOutcome.EMERGENCY

    def update(self, now: float, state: GripperState) -> str:
        if not self.started:
            raise RuntimeError("GraspMonitor.update() before start()")
        if self.outcome in GraspOutcome.EMERGENCY or self.outcome in (GraspOutcome.NOTHING, GraspOutcome.SLIPPED):
            return self.outcome
        lim, gm = self.config.robot.limits, self.settings
        if state.fault:
            self.outcome = GraspOutcome.FAULT
            return self.outcome
        max_force = self.mode.gripper_caps(self.config)[1]
        if state.load > max_force * (1.0 + lim.measurement_tolerance):
            self.outcome = GraspOutcome.OVERLOAD
            return self.outcome
        if self._last_width is None or abs(state.width_mm - self._last_width) > gm.width_deadband_mm:
            self._last_width, self._last_change = state.width_mm, now
        closed = self.config.gripper.stroke_mm[0]
        min_load = self.config.gripper.grasp_min_load
        if self.outcome == GraspOutcome.HOLDING:
            if state.load < gm.slip_load_fraction * min_load or state.width_mm < self._grasp_width - gm.slip_mm:
                self.outcome = GraspOutcome.SLIPPED
            return self.outcome
        if state.moving:
            # "Moving" is the servo's own flag: a position servo squeezing an object at its current limit never
            # reaches its goal and may report moving for ever. Jaws that no longer change width are judged by
            # width and load like still ones: loaded on something is a grasp, unloaded short of closed a stall.
            self._still_since = None
            if now - self._last_change >= gm.stall_s or now - self._t0 >= gm.timeout_s:
                self.outcome = self._judge(state, closed, min_load, stalled=True)
            return self.outcome
        if self._still_since is None:
            self._still_since = now
        if now - self._still_since >= gm.settle_s:
            self.outcome = self._judge(state, closed, min_load, stalled=False)
        elif now - self._t0 >= gm.timeout_s:
            self.outcome = GraspOutcome.STALL
        return self.outcome

    def _judge(self, state: GripperState, closed: float, min_load: float, stalled: bool) -> str:
        """Held (loaded, short of closed), empty (closed) or, for jaws stuck while moving, a stall.

        Jaws stopped short of closed without load are blocked by something that does not push back (or by the
        mechanism): still ones hold nothing, "moving" ones are stalled and must be opened.
        """
        if state.width_mm <= closed + self.settings.empty_mm:
            return GraspOutcome.NOTHING
        if state.load >= min_load:
            self._grasp_width = state.width_mm
            return GraspOutcome.HOLDING
        return GraspOutcome.STALL if stalled else GraspOutcome.NOTHING
