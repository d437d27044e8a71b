"""Parameters several actions share (a private module: discovery skips it)."""

from __future__ import annotations

from arrc_bt.actions.registry import Param

SPEED = Param("number", "TCP speed along the path", "mm/s", ("plan_bounds.min_speed_mm_s", "limits.max_tcp_speed_mm_s"),
              default_key="defaults.speed_mm_s")
HOVER = Param("number", "height of the hover pose above the object's grasp point", "mm", "plan_bounds.hover_mm",
              default_key="defaults.hover_mm")
# SDK units say nothing about which cap applies, so the gripper's two name theirs (speeds in mm/s and deg/s
# get theirs from the unit: registry.UNIT_LIMITS).
GRIP_SPEED = Param("number", "jaw speed", "SDK units", ("plan_bounds.min_grip_speed_sdk", "limits.gripper_max_speed"),
                   default_key="defaults.grip_speed_sdk", limit="limits.gripper_max_speed")
GRIP_FORCE = Param("number", "grip force", "SDK units", ("plan_bounds.min_grip_force_sdk", "limits.gripper_max_force"),
                   default_key="defaults.grip_force_sdk", limit="limits.gripper_max_force")
WIDTH = Param("number", "jaw opening", "mm", "gripper.stroke_mm", default_key="gripper.max_width_mm")


def target(doc: str, required: bool = True) -> Param:
    """An object label parameter."""
    return Param("label", doc, "-", required=required)
