"""What a released object would rest on: the table, a container's floor or the top of another object.

Opening the gripper while holding something is a release: the object falls until something holds it up.
It comes to rest where its centre of mass lies over a supporting face below it (a container's inner floor,
a surface object's top face, the table top); over none it falls to the floor. The release gate (before
OPEN_GRIPPER opens the jaws, :func:`arrc_bt.safety.gates.gate_release`) asks this of the world model (where
the objects were seen), and the ``released`` success condition asks it of the simulator's ground truth
(where they are), with the same geometry from ``config/objects.yaml``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from arrc_bt.objects import ObjectSpec, TableSpec

#: The table's name as a support (and as a success condition's surface).
TABLE = "table"


@dataclass(frozen=True)
class Support:
    """A face something can rest on.

    Attributes:
        name: ``table`` or the object's label.
        kind: ``table``, ``container`` (its inner floor) or ``surface`` (its top face).
        T: the support's frame in the base frame (4x4, mm).
        face: ``(xmin, ymin, xmax, ymax)`` of the face in that frame.
        top_z: the face's height in that frame (mm).
    """

    name: str
    kind: str
    T: np.ndarray
    face: tuple[float, float, float, float]
    top_z: float

    def holds(self, xy_world: Any) -> bool:
        """Whether a centre of mass at ``xy_world`` lies over the face (edges included)."""
        p = np.linalg.inv(self.T) @ np.array([float(xy_world[0]), float(xy_world[1]), 0.0, 1.0])
        x0, y0, x1, y1 = self.face
        return bool(x0 <= p[0] <= x1 and y0 <= p[1] <= y1)

    def height_at(self, xy_world: Any) -> float:
        """Base-frame height (mm) of the face below ``xy_world`` (the face is level for an upright support)."""
        p = np.linalg.inv(self.T) @ np.array([float(xy_world[0]), float(xy_world[1]), 0.0, 1.0])
        return float((self.T @ np.array([p[0], p[1], self.top_z, 1.0]))[2])

    def describe(self) -> str:
        x0, y0, x1, y1 = self.face
        if self.kind == "table":
            cx, cy = self.T[0, 3], self.T[1, 3]
            return f"table x {cx + x0:.0f}..{cx + x1:.0f}, y {cy + y0:.0f}..{cy + y1:.0f} mm"
        what = "inner floor" if self.kind == "container" else "top face"
        return f"{self.name}'s {what} {x1 - x0:.0f} x {y1 - y0:.0f} mm"


def table_support(table: TableSpec) -> Support:
    """The table top as a support."""
    T = np.eye(4)
    T[:2, 3] = table.center_xy_mm
    sx, sy = table.size_mm[0] / 2.0, table.size_mm[1] / 2.0
    return Support(TABLE, "table", T, (-sx, -sy, sx, sy), float(table.top_z_mm))


def object_support(label: str, spec: ObjectSpec, T: np.ndarray) -> Support:
    """An object as a support: a container by its inner floor, anything else by its top face (the parts that
    reach its top: a box's lid, a bottle's cap)."""
    if spec.container is not None:
        hx, hy = (float(v) / 2.0 for v in spec.container.inner_size_mm)
        return Support(label, "container", np.asarray(T, float), (-hx, -hy, hx, hy), float(spec.container.floor_mm))
    top = spec.height_mm()
    tops = [c for c in (p.corners_mm() for p in spec.all_parts()) if c[:, 2].max() >= top - 1.0]
    xy = np.concatenate(tops)[:, :2]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    return Support(label, "surface", np.asarray(T, float), (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])),
                   float(top))


@dataclass(frozen=True)
class Landing:
    """Where a released object would come to rest: the support under its centre of mass (None: the floor),
    and how far its lowest point would drop onto it."""

    support: Support | None
    drop_mm: float
    com_xy: tuple[float, float]


def landing(com_world: Any, lowest_z: float, supports: Iterable[Support], reach_mm: float = 0.0) -> Landing:
    """The highest support under ``com_world`` whose face is not above the object's lowest point.

    Args:
        com_world: the object's centre of mass, base frame (mm).
        lowest_z: the base-frame height of its lowest point (mm).
        supports: the faces to consider (the table and the objects around, the held one excluded).
        reach_mm: how far above ``lowest_z`` a face may be and still count as under it (the estimate of the
            lowest point is that uncertain).
    """
    xy = (float(com_world[0]), float(com_world[1]))
    under = [(s.height_at(xy), s) for s in supports if s.holds(xy)]
    under = [(z, s) for z, s in under if z <= lowest_z + reach_mm]
    if not under:
        return Landing(None, float("inf"), xy)
    z, best = max(under, key=lambda zs: zs[0])
    return Landing(best, float(lowest_z - z), xy)
