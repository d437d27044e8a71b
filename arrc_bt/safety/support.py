"""What a released object would rest on: the table, a container's floor or the top of another object.

Opening the gripper while holding something is a release: the object falls until something holds it up.
It comes to rest where its centre of mass lies over a supporting face below it (a container's inner floor,
a surface object's top face, the table top); over none it falls to the floor. The release gate (before
OPEN_GRIPPER opens the jaws, :func:`arrc_bt.safety.gates.gate_release`) asks this of the world model (where
the objects were seen), and the ``released`` success condition asks it of the simulator's ground truth
(where they are), with the same geometry from ``config/objects.yaml``.
"""

from __future__ import annotations

import math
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


# -------------------------------------------------------------------------------------------- stacking


@dataclass(frozen=True)
class Stability:
    """Whether an object set down on a surface object's top face would stand there.

    Attributes:
        contact: the part of the object's footprint resting on the face, (k, 2) in the support frame (mm).
        support_fraction: that area over the smaller of the footprint's and the face's areas (a sponge across a
            small cube rests on all of the cube's top; a cube on a wide lid rests with all of its footprint).
        com_margin_mm: how far its centre of mass lies inside the contact polygon (negative: outside it).
        com_height_mm: the centre of mass above the face.
        tip_deg: the tilt at which it would tip over the nearest edge with its centre of mass placed off by the
            position uncertainty, ``atan((margin - uncertainty) / height)``.
        why: empty when it stands, else what fails, with the numbers.
    """

    contact: np.ndarray
    support_fraction: float
    com_margin_mm: float
    com_height_mm: float
    tip_deg: float
    why: str = ""

    @property
    def ok(self) -> bool:
        return not self.why


def stability(held: ObjectSpec, T_support_held: np.ndarray, support: Support, *, min_fraction: float,
              min_margin_mm: float, min_tip_deg: float) -> Stability:
    """Would ``held``, its frame at ``T_support_held`` in the support's frame, stand on the support's face?

    From the object's geometry (``config/objects.yaml``): its contact footprint is the hull of the parts that
    reach its resting surface (the screwdriver's handle, not its raised shaft); that hull clipped to the face
    is what holds it. It stands when the contact is at least ``min_fraction`` of the smaller of the footprint
    and the face (``placement.stack_support_fraction``), its centre
    of mass lies at least ``min_margin_mm`` inside the contact polygon (the placement's position error), and
    the tilt that would tip it over the nearest edge, with the centre of mass off by that error, is at least
    ``min_tip_deg`` (a tall, narrow object on a small lid tips at a few degrees: the height/width ratio).
    """
    from arrc_bt.scene import convex_hull

    feet = [p.corners_mm() for p in held.all_parts()]
    feet = [c for c in feet if c[:, 2].min() <= 1.0]                     # parts that reach the resting surface
    R, t = np.asarray(T_support_held, float)[:2, :2], np.asarray(T_support_held, float)[:2, 3]
    footprint = convex_hull(np.concatenate(feet)[:, :2] @ R.T + t)
    x0, y0, x1, y1 = support.face
    contact = _clip(footprint, (x0, y0, x1, y1))
    area = min(_area(footprint), (x1 - x0) * (y1 - y0))
    fraction = _area(contact) / area if area > 0 else 0.0
    com = held.center_of_mass_mm()
    com_xy = R @ com[:2] + t
    margin = _inside_margin(com_xy, contact)
    height = float(com[2])
    worst = margin - min_margin_mm                                      # the centre of mass placed off by that much
    tip = math.degrees(math.atan2(worst, height)) if worst > 0 else 0.0
    what = f"'{support.name}'s top face ({x1 - x0:.0f} x {y1 - y0:.0f} mm)"
    why = ""
    if fraction < min_fraction:
        why = (f"its footprint would meet {what} over {_area(contact):.0f} mm2, {100 * fraction:.0f} % of the "
               f"smaller of the two; stacking needs {100 * min_fraction:.0f} % (placement.stack_support_fraction)")
    elif margin < min_margin_mm:
        why = (f"its centre of mass would be {margin:.1f} mm inside the edge of its support on {what}; "
               f"it needs {min_margin_mm:g} mm (the placement's position uncertainty)")
    elif tip < min_tip_deg:
        why = (f"its centre of mass {height:.0f} mm high, {margin:.1f} mm from the nearest edge of its support "
               f"on {what} ({min_margin_mm:g} mm of it placement error), tips over at {tip:.1f} degrees; "
               f"stacking needs {min_tip_deg:g} "
               f"(success.yaml resting_on.max_tilt_deg: a support tilted that much still counts as level)")
    return Stability(contact, round(fraction, 3), round(margin, 1), round(height, 1), round(tip, 1), why)


def _clip(poly: np.ndarray, rect: tuple[float, float, float, float]) -> np.ndarray:
    """The convex polygon ``poly`` (counter-clockwise) clipped to an axis-aligned rectangle (Sutherland-Hodgman)."""
    x0, y0, x1, y1 = rect
    out = [tuple(p) for p in poly]
    for axis, bound, keep_below in ((0, x0, False), (0, x1, True), (1, y0, False), (1, y1, True)):
        src, out = out, []
        for i, cur in enumerate(src):
            prev = src[i - 1]

            def inside(p: tuple[float, float]) -> bool:
                return p[axis] <= bound if keep_below else p[axis] >= bound  # noqa: B023

            if inside(cur):
                if not inside(prev):
                    out.append(_cut(prev, cur, axis, bound))
                out.append(cur)
            elif inside(prev):
                out.append(_cut(prev, cur, axis, bound))
        if not out:
            return np.zeros((0, 2))
    return np.asarray(out, float)


def _cut(a: tuple[float, float], b: tuple[float, float], axis: int, bound: float) -> tuple[float, float]:
    s = (bound - a[axis]) / (b[axis] - a[axis])
    return (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]))


def _area(poly: np.ndarray) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0)


def _inside_margin(p: np.ndarray, poly: np.ndarray) -> float:
    """Signed distance from ``p`` to the edges of the convex polygon ``poly`` (positive inside)."""
    if len(poly) < 3:
        return -math.inf
    if np.dot(poly[:, 0], np.roll(poly[:, 1], -1)) - np.dot(poly[:, 1], np.roll(poly[:, 0], -1)) < 0:
        poly = poly[::-1]                                                   # counter-clockwise
    margins = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        e = b - a
        n = np.array([-e[1], e[0]]) / np.linalg.norm(e)                     # inward normal
        margins.append(float(np.dot(p - a, n)))
    return min(margins)
