"""The height map: the highest thing the camera has seen in each cell of the reachable table.

Tags locate the objects the task names; everything else on the table (a shelf, untagged clutter, an object
this run already put down) has no tag. Depth sees all of it, so every look of a scan adds its eye-in-hand depth
frame here: each pixel is deprojected with the camera's intrinsics and placed in the base frame through the
hand-eye mount and the joints at capture; points within ``table_band_mm`` of the table top are the table,
points on the gripper (or the object it holds) are dropped; the rest are binned into a grid of ``cell_mm``
cells. A cell's height in one frame is its ``min_points``-th highest point (one flying pixel cannot raise
it). Within one scan a cell keeps the highest any view gave it; the first view of a later scan replaces it
(objects move between scans: the arm moved them). A cell no frame has seen is **unknown**, which is not
**free**: a known cell at the table's height is free. Settings: ``config/manipulation.yaml`` ``height_map``.

Public API (stable; heights are base-frame z in mm, the table top is a known cell's lowest value):

- :meth:`HeightMap.height_at` ``(xy) -> float | None``: the top of the cell at ``xy`` (None: unknown, or off
  the map);
- :meth:`HeightMap.max_in_box` ``(center_xy, half_extents, yaw_deg=0, exclude=None) -> float | None``: the
  highest known cell in an oriented rectangle (None: no known cell in it);
- :meth:`HeightMap.unknown_fraction` ``(center_xy, half_extents, yaw_deg=0) -> float``: how much of a
  rectangle no frame has seen;
- :meth:`HeightMap.free_cells` ``(center_xy, half_extents, yaw_deg=0, max_top_z=...) -> (N, 2)``: centres of
  the known cells of a rectangle whose top is at most ``max_top_z`` (default: the table band);
- :meth:`HeightMap.occupied` ``(min_above_table_mm=...) -> (N, 3)``: centre xy and top z of every known cell
  standing above the table;
- :meth:`HeightMap.box_mask` ``(center_xy, half_extents, yaw_deg=0) -> bool grid``: the cells of a rectangle
  (for an ``exclude`` mask);
- :meth:`HeightMap.summary` and :meth:`HeightMap.save` (``height_map.npz`` and ``height_map.png``) for the run
  record.

The swept-volume check (:mod:`arrc_bt.safety.collision`) reads the grid arrays directly (``top``, ``known``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from arrc_bt.config import Config
    from arrc_bt.manipulation import HeightMapSettings
    from arrc_bt.ports import Frame

#: A box in a frame: (centre xyz, half extents xyz), mm.
Box = tuple[np.ndarray, np.ndarray]


@dataclass
class HeightMap:
    """A grid of cell tops over the reachable table (base frame, mm).

    Attributes:
        origin_xy: the centre of cell (0, 0).
        cell_mm: the cell size.
        shape: cells along x and y.
        table_z: the table top.
        settings: the ``height_map`` settings.
        top: per-cell top z (NaN where unknown).
        known: per-cell: some frame has seen it.
    """

    origin_xy: tuple[float, float]
    cell_mm: float
    shape: tuple[int, int]
    table_z: float
    settings: HeightMapSettings
    top: np.ndarray = field(init=False)
    known: np.ndarray = field(init=False)
    frames: int = 0
    scans: int = 0
    _epoch: np.ndarray = field(init=False, repr=False)
    _ray_cache: Any = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.top = np.full(self.shape, np.nan)
        self.known = np.zeros(self.shape, dtype=bool)
        self._epoch = np.zeros(self.shape, dtype=int)

    @classmethod
    def for_table(cls, config: Config, table_center_xy: Sequence[float], table_size_xy: Sequence[float],
                  table_z_mm: float) -> HeightMap:
        """The grid over the table top's part inside the workspace's x/y."""
        from arrc_bt.manipulation import manipulation

        s = manipulation(config).height_map
        ws = config.robot.limits.workspace_mm
        (cx, cy), (sx, sy) = table_center_xy, table_size_xy
        x0, x1 = max(ws.x[0], cx - sx / 2), min(ws.x[1], cx + sx / 2)
        y0, y1 = max(ws.y[0], cy - sy / 2), min(ws.y[1], cy + sy / 2)
        n = (max(1, math.ceil((x1 - x0) / s.cell_mm)), max(1, math.ceil((y1 - y0) / s.cell_mm)))
        return cls((x0 + s.cell_mm / 2, y0 + s.cell_mm / 2), float(s.cell_mm), n, float(table_z_mm), s)

    # ------------------------------------------------------------------------------------------ input

    def begin_scan(self) -> None:
        """A new scan: the first view of each cell from now on replaces what earlier scans said of it."""
        self.scans += 1

    def add_frame(self, frame: Frame, T_base_cam: np.ndarray, T_base_tcp: np.ndarray,
                  tool_boxes_tcp: Sequence[Box] = ()) -> int:
        """Fuse one depth frame taken with the camera at ``T_base_cam``; returns how many cells it saw.

        ``tool_boxes_tcp``: boxes in the TCP frame (the gripper, a held object) whose points are the arm's own,
        not the table's; each is grown by ``arm_clearance_mm``.
        """
        pts = self._points(frame, T_base_cam)
        pts = self._drop_tool(pts, T_base_tcp, tool_boxes_tcp)
        cells, values = self._cell_values(pts)
        if len(cells) == 0:
            return 0
        ix, iy = np.unravel_index(cells, self.shape)
        fresh = self._epoch[ix, iy] < self.scans
        old = np.where(fresh | ~self.known[ix, iy], -np.inf, self.top[ix, iy])
        self.top[ix, iy] = np.maximum(old, values)
        self.known[ix, iy] = True
        self._epoch[ix, iy] = self.scans
        self.frames += 1
        return len(cells)

    def _points(self, frame: Frame, T_base_cam: np.ndarray) -> np.ndarray:
        """The frame's valid depth pixels (every ``pixel_stride``-th), as base-frame points (N, 3)."""
        s, intr = self.settings, frame.intrinsics
        depth = np.asarray(frame.depth_m)[::s.pixel_stride, ::s.pixel_stride]
        xn, yn = self._rays(intr)
        ok = (depth > 0) & (depth <= s.max_range_mm / 1000.0) & np.isfinite(depth)
        z = depth[ok].astype(float) * 1000.0
        x, y = xn[ok], yn[ok]
        R, t = T_base_cam[:3, :3], T_base_cam[:3, 3]
        out = np.empty((len(z), 3))
        for i in range(3):        # R @ (x z, y z, z) + t, column by column (faster than a skinny matmul)
            out[:, i] = (R[i, 0] * x + R[i, 1] * y + R[i, 2]) * z + t[i]
        return out

    def _rays(self, intr: Any) -> tuple[np.ndarray, np.ndarray]:
        """Normalised image coordinates of the sampled pixels (cached per intrinsics)."""
        key = (intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy)
        if self._ray_cache is None or self._ray_cache[0] != key:
            stride = self.settings.pixel_stride
            v, u = np.mgrid[0:intr.height:stride, 0:intr.width:stride]
            self._ray_cache = (key, (u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy)
        return self._ray_cache[1], self._ray_cache[2]

    def _drop_tool(self, pts: np.ndarray, T_base_tcp: np.ndarray, boxes: Sequence[Box]) -> np.ndarray:
        if not boxes or len(pts) == 0:
            return pts
        pad = self.settings.arm_clearance_mm
        lo = np.min([c - h for c, h in boxes], axis=0) - pad
        hi = np.max([c + h for c, h in boxes], axis=0) + pad
        # only points within the tool's reach of the TCP can be on it (most are the table, far below)
        reach = float(np.max(np.maximum(np.abs(lo), np.abs(hi)))) * math.sqrt(3.0)
        cand = np.flatnonzero(np.sum((pts - T_base_tcp[:3, 3]) ** 2, axis=1) <= reach * reach)
        if len(cand) == 0:
            return pts
        local = to_frame(pts[cand], T_base_tcp)
        on_tool = np.zeros(len(cand), dtype=bool)
        for centre, half in boxes:
            on_tool |= np.all(np.abs(local - centre) <= half + pad, axis=1)
        keep = np.ones(len(pts), dtype=bool)
        keep[cand[on_tool]] = False
        return pts[keep]

    def _cell_values(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat cell indices seen by ``pts`` and each one's ``min_points``-th highest point (the table band
        counted as the table top)."""
        ix, iy, inside = self._index(pts[:, :2])
        z = np.where(pts[:, 2] < self.table_z + self.settings.table_band_mm, self.table_z, pts[:, 2])[inside]
        flat = np.ravel_multi_index((ix[inside], iy[inside]), self.shape)
        if len(flat) == 0:
            return flat, z
        order = np.lexsort((-z, flat))
        flat, z = flat[order], z[order]
        starts = np.r_[0, np.flatnonzero(np.diff(flat)) + 1]
        counts = np.diff(np.r_[starts, len(flat)])
        n = self.settings.min_points
        ok = counts >= n
        return flat[starts[ok]], z[starts[ok] + n - 1]

    def _index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices of points ``xy`` (N, 2) and whether each lies on the map."""
        ix = np.floor((xy[:, 0] - self.origin_xy[0]) / self.cell_mm + 0.5).astype(int)
        iy = np.floor((xy[:, 1] - self.origin_xy[1]) / self.cell_mm + 0.5).astype(int)
        inside = (ix >= 0) & (ix < self.shape[0]) & (iy >= 0) & (iy < self.shape[1])
        return ix, iy, inside

    # ----------------------------------------------------------------------------------------- output

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """x and y of every cell centre, each of the grid's shape."""
        xs = self.origin_xy[0] + self.cell_mm * np.arange(self.shape[0])
        ys = self.origin_xy[1] + self.cell_mm * np.arange(self.shape[1])
        return np.meshgrid(xs, ys, indexing="ij")

    def height_at(self, xy: Sequence[float]) -> float | None:
        """The top of the cell at ``xy`` (None: unknown, or off the map)."""
        ix, iy, inside = self._index(np.asarray(xy, dtype=float).reshape(1, 2))
        if not inside[0] or not self.known[ix[0], iy[0]]:
            return None
        return float(self.top[ix[0], iy[0]])

    def box_mask(self, center_xy: Sequence[float], half_extents: Sequence[float], yaw_deg: float = 0.0
                 ) -> np.ndarray:
        """The cells whose centre lies in the rectangle (``half_extents`` along its own x/y, turned ``yaw_deg``)
        or that the rectangle's centre falls in."""
        c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
        ex = abs(c) * half_extents[0] + abs(s) * half_extents[1]     # the rectangle's x/y bounding box
        ey = abs(s) * half_extents[0] + abs(c) * half_extents[1]
        i0, j0 = (max(0, math.floor((center_xy[k] - e - self.origin_xy[k]) / self.cell_mm)) for k, e in
                  ((0, ex), (1, ey)))
        i1 = min(self.shape[0], math.ceil((center_xy[0] + ex - self.origin_xy[0]) / self.cell_mm) + 1)
        j1 = min(self.shape[1], math.ceil((center_xy[1] + ey - self.origin_xy[1]) / self.cell_mm) + 1)
        mask = np.zeros(self.shape, dtype=bool)
        if i0 < i1 and j0 < j1:
            gx = self.origin_xy[0] + self.cell_mm * np.arange(i0, i1)[:, None]
            gy = self.origin_xy[1] + self.cell_mm * np.arange(j0, j1)[None, :]
            dx, dy = gx - center_xy[0], gy - center_xy[1]
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            mask[i0:i1, j0:j1] = (np.abs(lx) <= half_extents[0]) & (np.abs(ly) <= half_extents[1])
        ix, iy, inside = self._index(np.asarray(center_xy, dtype=float).reshape(1, 2))
        if inside[0]:
            mask[ix[0], iy[0]] = True
        return mask

    def max_in_box(self, center_xy: Sequence[float], half_extents: Sequence[float], yaw_deg: float = 0.0,
                   exclude: np.ndarray | None = None) -> float | None:
        """The highest known cell top in the rectangle, ``exclude`` cells left out (None: no known cell)."""
        mask = self.box_mask(center_xy, half_extents, yaw_deg) & self.known
        if exclude is not None:
            mask &= ~exclude
        return float(np.max(self.top[mask])) if mask.any() else None

    def unknown_fraction(self, center_xy: Sequence[float], half_extents: Sequence[float],
                         yaw_deg: float = 0.0) -> float:
        """The share of the rectangle's cells that no frame has seen (1.0 for a rectangle off the map)."""
        mask = self.box_mask(center_xy, half_extents, yaw_deg)
        return float(1.0 - self.known[mask].mean()) if mask.any() else 1.0

    def free_cells(self, center_xy: Sequence[float], half_extents: Sequence[float], yaw_deg: float = 0.0,
                   max_top_z: float | None = None) -> np.ndarray:
        """Centres (N, 2) of the rectangle's known cells whose top is at most ``max_top_z`` (default: the table
        band above the table top)."""
        limit = self.table_z + self.settings.table_band_mm if max_top_z is None else max_top_z
        mask = self.box_mask(center_xy, half_extents, yaw_deg) & self.known & (np.nan_to_num(self.top) <= limit)
        gx, gy = self.cell_centres()
        return np.c_[gx[mask], gy[mask]]

    def occupied(self, min_above_table_mm: float | None = None) -> np.ndarray:
        """Centre xy and top z (N, 3) of every known cell standing more than ``min_above_table_mm`` (default: the
        table band) above the table."""
        band = self.settings.table_band_mm if min_above_table_mm is None else min_above_table_mm
        mask = self.known & (np.nan_to_num(self.top, nan=-np.inf) > self.table_z + band)
        gx, gy = self.cell_centres()
        return np.c_[gx[mask], gy[mask], self.top[mask]]

    def summary(self) -> dict[str, Any]:
        """A compact account for the record: extent, coverage, what stands above the table."""
        occ = self.occupied()
        tallest = occ[np.argmax(occ[:, 2])] if len(occ) else None
        return {
            "cell_mm": self.cell_mm, "shape": list(self.shape), "frames": self.frames, "scans": self.scans,
            "origin_xy_mm": [round(v, 1) for v in self.origin_xy],
            "known_fraction": round(float(self.known.mean()), 3),
            "occupied_cells": len(occ),
            "tallest_mm": None if tallest is None else {
                "xy": [round(float(v), 1) for v in tallest[:2]], "top_z": round(float(tallest[2]), 1)},
        }

    def save(self, folder: str | Path) -> list[Path]:
        """``height_map.npz`` (tops, known mask, grid origin and cell) and ``height_map.png`` (black: unknown,
        dark to bright: table to the tallest top, x down the image, y across) in ``folder``."""
        folder = Path(folder)
        npz, png = folder / "height_map.npz", folder / "height_map.png"
        np.savez_compressed(npz, top_z_mm=self.top, known=self.known, origin_xy_mm=np.asarray(self.origin_xy),
                            cell_mm=self.cell_mm, table_z_mm=self.table_z)
        above = np.clip(np.nan_to_num(self.top - self.table_z), 0.0, None)
        scale = max(float(above.max()), 1.0)
        grey = np.where(self.known, 40 + 215 * above / scale, 0).astype(np.uint8)
        png.write_bytes(_png(grey))
        return [npz, png]


def to_frame(pts: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Points (N, 3) in the base frame expressed in the frame ``T`` (column by column: faster than a matmul)."""
    d = pts - T[:3, 3]
    R = T[:3, :3]
    return np.stack([d[:, 0] * R[0, i] + d[:, 1] * R[1, i] + d[:, 2] * R[2, i] for i in range(3)], axis=1)


def _png(grey: np.ndarray) -> bytes:
    """A greyscale PNG of a uint8 image, through OpenCV (already the perception's dependency)."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(grey, dtype=np.uint8))
    if not ok:
        raise OSError("OpenCV could not encode the height map as PNG")
    return buf.tobytes()
