"""The hardware's rated envelope, and the paper's Table I: the two fixed yardsticks for the caps in robot.yaml.

These are facts about the machine and the paper, not settings, so they live here and not in ``config/``:
a config file that could edit them could raise them.

* :data:`RATED` is the most the hardware is rated for. A cap in ``config/robot.yaml`` above it is refused
  at load time with the file and key (a cap the arm cannot honour is a typo or a misunderstanding, never a
  choice).
* :data:`TABLE_I` is what the paper's safety layer enforces. A cap that is looser than Table I loads (an
  integrator may have reasons) but every run says so loudly and the record keeps it
  (``summary.json: caps_beyond_table_i``).

Sources:
  UF850: UFACTORY's published xArm/850 motion envelope ("Guide to run robotic arm at the maximum speed",
  UFACTORY docs, firmware 2.0+): TCP 1000 mm/s, 50000 mm/s², 100000 mm/s³; joints 180 °/s, 1146 °/s²,
  28647 °/s³; reach 850 mm, shoulder (J1 origin) 364 mm above the base (UF850 description package).
  Gripper: the SDK scale our gripper speaks (speed 0..5000, force 0..100 %, see config/gripper).
  Table I: the paper's software limits (150 mm/s, 30 °/s, 1000 mm/s², workspace x [150, 650], y [-300, 300],
  z [50, 500] mm, gripper speed 300 and force 100 SDK units, check interval 0.1 s, single move 400 mm).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Rated:
    """One rated maximum: the ``limits`` key it bounds, its value and where the value comes from."""

    key: str
    value: float
    unit: str
    source: str


_UF850 = "UF850 rated envelope (UFACTORY docs)"
_GRIPPER = "gripper SDK scale (0..5000 speed, 0..100 % force)"

#: The hardware's rated maxima, by ``limits`` key.
RATED: dict[str, Rated] = {r.key: r for r in (
    Rated("max_tcp_speed_mm_s", 1000.0, "mm/s", _UF850),
    Rated("max_tcp_acc_mm_s2", 50000.0, "mm/s²", _UF850),
    Rated("max_tcp_jerk_mm_s3", 100000.0, "mm/s³", _UF850),
    Rated("max_joint_speed_deg_s", 180.0, "°/s", _UF850),
    Rated("max_joint_acc_deg_s2", 1146.0, "°/s²", _UF850),
    Rated("gripper_max_speed", 5000.0, "SDK units", _GRIPPER),
    Rated("gripper_max_force", 100.0, "SDK units", _GRIPPER),
    Rated("max_single_move_mm", 1700.0, "mm", "UF850 reach 850 mm: no straight move is longer than its diameter"),
)}

#: The UF850's reach (mm) and its shoulder height above the base (mm): the workspace box must lie inside.
REACH_MM = 850.0
SHOULDER_Z_MM = 364.0

#: The paper's Table I: ``limits`` key -> value, and the workspace box (mm).
TABLE_I: dict[str, float] = {
    "max_tcp_speed_mm_s": 150.0, "max_joint_speed_deg_s": 30.0, "max_tcp_acc_mm_s2": 1000.0,
    "gripper_max_speed": 300.0, "gripper_max_force": 100.0, "max_single_move_mm": 400.0,
}
TABLE_I_CHECK_INTERVAL_S = 0.1
TABLE_I_WORKSPACE_MM = {"x": (150.0, 650.0), "y": (-300.0, 300.0), "z": (50.0, 500.0)}


def rated_problems(limits: Any) -> list[tuple[str, str]]:
    """``(key, reason)`` for every cap above the hardware's rated maximum (keys relative to ``limits``)."""
    problems = []
    for key, rated in RATED.items():
        value = getattr(limits, key)
        if value > rated.value:
            problems.append((key, f"{value:g} is above the hardware's rated {rated.value:g} {rated.unit} "
                                  f"({rated.source}): no setting may exceed what the arm is rated for"))
    bounds = {"x": (-REACH_MM, REACH_MM), "y": (-REACH_MM, REACH_MM),
              "z": (SHOULDER_Z_MM - REACH_MM, SHOULDER_Z_MM + REACH_MM)}
    for axis, (lo, hi) in limits.workspace_mm.axes():
        rlo, rhi = bounds[axis]
        if lo < rlo or hi > rhi:
            problems.append((f"workspace_mm.{axis}", f"[{lo:g}, {hi:g}] reaches outside what the UF850 can "
                                                     f"reach ({rlo:g} .. {rhi:g} mm; reach {REACH_MM:g} mm)"))
    return problems


def beyond_table_i(limits: Any) -> list[str]:
    """One line per cap looser than the paper's Table I (empty when the config is as strict or stricter)."""
    out = [f"limits.{key} {getattr(limits, key):g} (Table I: {value:g})"
           for key, value in TABLE_I.items() if getattr(limits, key) > value]
    if limits.check_interval_s > TABLE_I_CHECK_INTERVAL_S:
        out.append(f"limits.check_interval_s {limits.check_interval_s:g} (Table I: {TABLE_I_CHECK_INTERVAL_S:g})")
    for axis, (lo, hi) in limits.workspace_mm.axes():
        tlo, thi = TABLE_I_WORKSPACE_MM[axis]
        if lo < tlo or hi > thi:
            out.append(f"limits.workspace_mm.{axis} [{lo:g}, {hi:g}] (Table I: [{tlo:g}, {thi:g}])")
    return out


def loud_line(limits: Any) -> str | None:
    """The warning every run prints when a cap is looser than Table I, else None."""
    raised = beyond_table_i(limits)
    if not raised:
        return None
    return "!!! CAPS BEYOND THE PAPER'S TABLE I: " + "; ".join(raised) + " !!!"
