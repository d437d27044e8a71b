"""Fault injection for the twin: the evaluation's ``camera-dropout``, ``gripper-slip`` and ``arm-fault`` conditions.

Each fault wraps one of a :class:`~arrc_bt.sim.cell.SimCell`'s ports, so the core meets it exactly where it would
meet the real fault: through the port. Every random draw comes from one ``numpy`` generator seeded by the trial's
seed (and the fault's name), so a trial with the same seed and rates fails the same way on any machine.

What a rate means, per fault:

* ``camera-dropout:P``: each captured frame is dropped with probability P. A dropped frame is what a RealSense
  gives after a frame timeout with ``enable_auto_exposure`` recovering: black colour and no depth (zeros), at
  the capture time; perception sees no tag in it.
* ``gripper-slip:P``: each grasp (a close that ends squeezing something) slips with probability P: a moment
  after the jaws stop, their force drops to a trickle (the motor's current limit collapsing), so the object
  slides out of the jaws by friction and gravity, as it would on the real gripper.
* ``arm-fault:P``: with probability P per trial the arm's controller faults once, at a time drawn uniformly in
  the first ``ARM_FAULT_WINDOW_S`` seconds of sim time; while faulted every setpoint is refused (like the
  xArm in error state) until ``clear_fault`` (the emergency retreat's call).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence

import numpy as np

from arrc_bt.ports import Frame, GripperState

#: The faults this module injects, by the name ``arrc eval --condition`` uses.
KINDS = ("camera-dropout", "gripper-slip", "arm-fault")
#: When an injected arm fault may strike (s of sim time from the start of the run).
ARM_FAULT_WINDOW_S = 30.0
#: How long after the jaws stop on an object a slip sets in (s), and the force left in the jaws (SDK units).
SLIP_AFTER_S, SLIP_FORCE_SDK = 1.5, 1.0


def check_faults(faults: Sequence[tuple[str, float]]) -> None:
    """Raise ValueError naming the fault and the value when a kind is unknown or a rate is outside [0, 1]."""
    for kind, rate in faults:
        if kind not in KINDS:
            raise ValueError(f"unknown fault {kind!r} (known: {', '.join(KINDS)})")
        if not 0.0 <= float(rate) <= 1.0:
            raise ValueError(f"fault {kind}: rate {rate} outside [0, 1]")


def rng_for(kind: str, seed: int) -> np.random.Generator:
    """The generator of one fault in one trial: the trial seed and the fault's name (stable across processes)."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(kind.encode())])


class DroppingCamera:
    """A camera that drops frames at a rate (see the module docstring)."""

    def __init__(self, inner: object, rate: float, rng: np.random.Generator):
        self.inner, self.rate, self.rng = inner, float(rate), rng
        self.dropped = 0

    def capture(self) -> Frame:
        frame = self.inner.capture()  # type: ignore[attr-defined]
        if self.rng.random() >= self.rate:
            return frame
        self.dropped += 1
        return Frame(color=np.zeros_like(frame.color), depth_m=np.zeros_like(frame.depth_m),
                     intrinsics=frame.intrinsics, stamp=frame.stamp, joints=frame.joints)

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)


class SlippingGripper:
    """A gripper whose grasps slip at a rate (see the module docstring); ``on_step`` runs before each physics step."""

    def __init__(self, inner: object, rate: float, rng: np.random.Generator, now: Callable[[], float]):
        self.inner, self.rate, self.rng, self.now = inner, float(rate), rng, now
        self.slips = 0
        self._closing: tuple[float, float] | None = None     # (commanded width, speed) of the close under watch
        self._stopped_at: float | None = None
        self._slipping = False

    def command(self, width_mm: float, speed: float, force: float) -> None:
        was = self.inner.state().width_mm  # type: ignore[attr-defined]
        self.inner.command(width_mm, speed, force)  # type: ignore[attr-defined]
        closing = width_mm < was - 1.0
        self._closing = (width_mm, speed) if closing and self.rng.random() < self.rate else None
        self._stopped_at, self._slipping = None, False

    def state(self) -> GripperState:
        return self.inner.state()  # type: ignore[attr-defined]

    def emergency_open(self) -> None:
        self._closing = None
        self.inner.emergency_open()  # type: ignore[attr-defined]

    def on_step(self) -> None:
        if self._closing is None or self._slipping:
            return
        s = self.inner.state()  # type: ignore[attr-defined]
        if s.moving or s.load <= 0.0 or s.width_mm <= self._closing[0] + 0.5:
            self._stopped_at = None            # still closing, or closed on nothing: no grasp to lose
            return
        t = self.now()
        self._stopped_at = t if self._stopped_at is None else self._stopped_at
        if t - self._stopped_at >= SLIP_AFTER_S:
            self._slipping = True
            self.slips += 1
            self.inner.command(self._closing[0], self._closing[1], SLIP_FORCE_SDK)  # type: ignore[attr-defined]

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)


class FaultingArm:
    """An arm whose controller faults once per trial at a rate (see the module docstring)."""

    def __init__(self, inner: object, rate: float, rng: np.random.Generator, now: Callable[[], float]):
        self.inner, self.now = inner, now
        strikes = rng.random() < float(rate)
        self.at: float | None = float(rng.uniform(0.0, ARM_FAULT_WINDOW_S)) if strikes else None
        self._fault: str | None = None
        self.faults = 0

    def _check(self) -> None:
        if self.at is not None and self.now() >= self.at:
            self.at = None
            self.faults += 1
            self._fault = "injected controller fault (evaluation condition arm-fault): error state, motion refused"
            self.inner.stop()  # type: ignore[attr-defined]

    def joint_positions(self) -> np.ndarray:
        return self.inner.joint_positions()  # type: ignore[attr-defined]

    def command_joints(self, q: np.ndarray) -> None:
        self._check()
        if self._fault is None:
            self.inner.command_joints(q)  # type: ignore[attr-defined]

    def fault(self) -> str | None:
        self._check()
        return self._fault or self.inner.fault()  # type: ignore[attr-defined]

    def stop(self) -> None:
        self.inner.stop()  # type: ignore[attr-defined]

    def clear_fault(self) -> None:
        self._fault = None
        self.inner.clear_fault()  # type: ignore[attr-defined]

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)


class Faults:
    """The faults of one cell: its wrapped ports and what was injected (for the run record)."""

    def __init__(self, faults: Sequence[tuple[str, float]], seed: int, now: Callable[[], float]):
        check_faults(faults)
        self.rates = {kind: float(rate) for kind, rate in faults}
        self.seed, self.now = seed, now
        self.camera: DroppingCamera | None = None
        self.gripper: SlippingGripper | None = None
        self.arm: FaultingArm | None = None

    def wrap(self, arm: object, gripper: object, camera: object) -> tuple[object, object, object]:
        """The ports with this trial's faults around them (unchanged where no fault is asked for)."""
        r = self.rates
        if "camera-dropout" in r:
            camera = self.camera = DroppingCamera(camera, r["camera-dropout"], rng_for("camera-dropout", self.seed))
        if "gripper-slip" in r and gripper is not None:
            gripper = self.gripper = SlippingGripper(gripper, r["gripper-slip"], rng_for("gripper-slip", self.seed),
                                                     self.now)
        if "arm-fault" in r and arm is not None:
            arm = self.arm = FaultingArm(arm, r["arm-fault"], rng_for("arm-fault", self.seed), self.now)
        return arm, gripper, camera

    def on_step(self) -> None:
        if self.gripper is not None:
            self.gripper.on_step()

    def report(self) -> dict[str, object]:
        """What was injected: the rates and the counts (frames dropped, grasps slipped, arm faults)."""
        return {"rates": dict(self.rates), "seed": self.seed,
                "frames_dropped": self.camera.dropped if self.camera else 0,
                "grasps_slipped": self.gripper.slips if self.gripper else 0,
                "arm_faults": self.arm.faults if self.arm else 0}
