"""``config/gripper/gripper_config.yaml``: the gripper's stroke and SDK scales, its body and finger geometry, its
servo, and the grasp monitor's detection thresholds.

The geometry (:class:`GripperGeometry`) is the one source of the finger, pad, body and camera-housing sizes:
the twin's URDF is built from it, grasps are chosen with it and every move's swept volume is checked with it.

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
class GripperGeometry:
    """The fingers, the gripper body and the camera housing in the TCP frame (``geometry:``).

    The TCP frame: the jaws close along y, x runs across a finger's width, z points along the tool towards the
    object; the TCP sits midway between the pads at their centre height. The body hangs from the flange (its
    bottom ``tcp_offset_mm[2] - body_size_mm[2]`` above the TCP); the finger plates run from that bottom to
    ``finger_below_tcp_mm`` past the TCP.
    """

    pad_width_mm: float
    plate_thickness_mm: float
    pad_thickness_mm: float
    body_size_mm: tuple[float, float, float]
    camera_size_mm: tuple[float, float, float]

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "pad_width_mm", "plate_thickness_mm", "pad_thickness_mm")
        for key in ("body_size_mm", "camera_size_mm"):
            if not all(v > 0 for v in getattr(self, key)):
                problems.append((key, f"every size must be > 0, got {list(getattr(self, key))}"))
        return problems

    @property
    def finger_thickness_mm(self) -> float:
        """Pad and plate together: how far a finger reaches outside its jaw face."""
        return self.pad_thickness_mm + self.plate_thickness_mm


#: The only rates dynamixel-sdk's ``PortHandler.setBaudRate`` accepts (it has no custom baud rate).
SDK_BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1_000_000, 1_152_000,
                  2_000_000, 2_500_000, 3_000_000, 3_500_000, 4_000_000)


@dataclass(frozen=True)
class ServoConfig:
    """The Dynamixel servo behind the jaws (``servo:``); register values in the servo's raw units.

    Attributes:
        id, model, baudrate, port: where the servo is and what it must be (``config/gripper/servo_models.yaml``).
        position_closed, position_open: Goal Position pulses at the ends of the stroke.
        effort_limit: the servo's own ceiling written at start: Current Limit, or PWM Limit where the model has
            no current limit (MX-28).
        goal_effort_per_n, present_effort_per_n: effort-register units per newton of finger force, commanded
            (Goal Current / Goal PWM) and measured (Present Current / Present Load).
        overload_load, overload_s: a load (SDK units) above this for that long opens the jaws.
        stall_s: a move with no progress and no load for this long opens the jaws.
        position_tolerance: pulses from the goal that count as arrived.
        reply_retries: retries of a transaction that got no or a corrupt status packet.
        reply_timeout_ms: how long one try waits for its status packet (at least the SDK's own budget).
        reboot_timeout_s: how long a rebooted servo may take to answer again.
    """

    id: int
    model: str
    baudrate: int
    port: str
    position_closed: int
    position_open: int
    effort_limit: int
    goal_effort_per_n: float
    present_effort_per_n: float
    overload_load: float
    overload_s: float
    stall_s: float
    position_tolerance: int
    reply_retries: int
    reboot_timeout_s: float
    reply_timeout_ms: float = 0.0       # 0: the SDK's own budget (~36 ms at 57600 bps)

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "effort_limit", "goal_effort_per_n", "present_effort_per_n", "overload_load",
                             "overload_s", "stall_s", "position_tolerance", "reboot_timeout_s")
        problems += _non_negative(self, "reply_retries", "reply_timeout_ms")
        if not 0 <= self.id <= 252:
            problems.append(("id", f"must be a bus ID in 0..252, got {self.id}"))
        if self.baudrate not in SDK_BAUD_RATES:
            problems.append(("baudrate", f"{self.baudrate} is not a rate dynamixel-sdk accepts "
                                         f"({', '.join(map(str, SDK_BAUD_RATES))})"))
        if abs(self.position_open - self.position_closed) <= 2 * self.position_tolerance:
            problems.append(("position_open", f"{self.position_open} is within 2 x position_tolerance of "
                                              f"position_closed {self.position_closed}"))
        return problems


@dataclass(frozen=True)
class GripperConfig:
    stroke_mm: tuple[float, float]
    tcp_offset_mm: tuple[float, float, float]
    finger_below_tcp_mm: float
    sdk_speed_to_mm_s: float
    sdk_force_to_n: float
    grasp_min_load: float
    geometry: GripperGeometry
    servo: ServoConfig
    grasp_monitor: GraspMonitorSettings

    @property
    def max_width_mm(self) -> float:
        return self.stroke_mm[1]

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "sdk_speed_to_mm_s", "sdk_force_to_n", "grasp_min_load")
        problems += _non_negative(self, "finger_below_tcp_mm")
        lo, hi = self.stroke_mm
        pad_half = self.geometry.pad_width_mm / 2.0
        if self.finger_below_tcp_mm < pad_half:
            problems.append(("finger_below_tcp_mm", f"{self.finger_below_tcp_mm} is less than half the pad "
                                                    f"height ({pad_half:g} mm): the tips end past the pads"))
        if self.tcp_offset_mm[2] - self.geometry.body_size_mm[2] <= pad_half:
            problems.append(("geometry.body_size_mm", f"the body ({self.geometry.body_size_mm[2]:g} mm) leaves no "
                                                      f"room for the pads under it at tcp_offset_mm z "
                                                      f"{self.tcp_offset_mm[2]:g}"))
        if not 0 <= lo < hi:
            problems.append(("stroke_mm", f"needs 0 <= closed < open, got [{lo}, {hi}]"))
        if self.servo.overload_load <= self.grasp_min_load:
            problems.append(("servo.overload_load", f"{self.servo.overload_load} must exceed grasp_min_load "
                                                    f"{self.grasp_min_load}"))
        for key in ("slip_mm", "empty_mm"):
            if getattr(self.grasp_monitor, key) >= hi - lo:
                problems.append((f"grasp_monitor.{key}", f"{getattr(self.grasp_monitor, key)} is not below the "
                                                         f"stroke {hi - lo:g} mm"))
        return problems
