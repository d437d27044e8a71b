"""The height map: what the depth camera has seen on the reachable table, overhangs and the space below them.

Tags locate the objects the task names; everything else on the table (a shelf, untagged clutter, an object
this run already put down) has no tag. Depth sees all of it, so every look adds its eye-in-hand depth frame
here. Each sampled pixel is deprojected with the camera's intrinsics and placed in the base frame through the
hand-eye mount and the joints at capture; points within ``table_band_mm`` of the table top are the table;
points on the gripper, the object it holds or the arm's own links are dropped (the camera sees its fingers,
and an oblique view can see the forearm). The rest is evidence in a grid of ``cell_mm`` voxels from the table
band up to the workspace's ceiling:

- a voxel with at least ``min_points`` points of one frame is **occupied** (one flying pixel is not);
- every depth ray marks the voxels it passes through, up to a cell short of where it ends, as **free**
  ("ray carving"): an oblique view under a shelf's plate shows the space below it empty;
- a voxel no ray reached stays **unknown**.

Within one scan occupied wins over free (a ray grazing an object's edge does not erase it); the first evidence
of a later scan replaces what earlier scans said of a voxel (the arm moves things between scans).

From the voxels each column (a cell of the table) gets two layers: the **top run** (the highest occupied voxel
and everything below it down to the first gap of at least ``_MIN_GAP_CELLS`` free voxels: unknown space below
a seen surface is solid, a box's inside is never seen) and, when there is such a gap, the **base** (the top of
the highest occupied voxel below it). So the column is solid over ``[table, base_top]`` and
``[over_lo, top]`` with free space between, or solid over ``[table, top]`` when no gap was seen. A gap's base
is at least what stands in the eight cells around it (:meth:`HeightMap._widen`: a ray through the free part of
a cell an object's edge only partly fills must not open a gap beside it). Unknown
space with nothing seen above it (a part of the table no look reached, or the shadow of a top-down view
between the carved space under a plate and what stands below) is not solid: the swept-volume check treats it
as empty and the travel height as the tallest object of the library (:meth:`CellExecutor.clear_height
<arrc_bt.executor.CellExecutor.clear_height>`). Each column also keeps the x/y extent of the points that
made it occupied, so a cell only partly covered by a plate's edge is not an obstacle over the whole cell.
Settings: ``config/manipulation.yaml`` ``height_map``.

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
- :attr:`HeightMap.standing_top`: per cell, the top of what stands on the table (the base where a gap under an
  overhang was seen, else the top): a placement under a shelf's plate asks this, not ``top``;
- :meth:`HeightMap.summary` and :meth:`HeightMap.save` (``height_map.npz`` and ``height_map.png``) for the run
  record.

The swept-volume check (:mod:`arrc_bt.safety.collision`) reads the layer arrays directly (``top``, ``known``,
``over_lo``, ``base_top``, ``extent``). Tests and tools may write ``top``/``known`` directly: a cell with no
seen gap (``over_lo`` NaN) and no extent (NaN) is solid from the table to its top over the whole cell.
"""

from __future__ import annotations

import copy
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
#: A link of the arm: (start xyz, end xyz, radius), base frame, mm.
Tube = tuple[np.ndarray, np.ndarray, float]


#: A gap under an overhang counts once it is this many free voxels tall: a ray grazing an object's edge frees a
#: cell or two of a column the object partly fills, and no part of the tool fits in a gap thinner than this.
_MIN_GAP_CELLS = 3
#: Carving samples a ray this many cells apart: a ray crossing a voxel near its corner may skip it (the voxel
#: stays unknown, which is the safe side), one crossing it squarely never does.
_CARVE_STEP = 0.85


@dataclass
class HeightMap:
    """Voxel evidence over the reachable table (base frame, mm) and the per-cell layers drawn from it.

    Attributes:
        origin_xy: the centre of cell (0, 0).
        cell_mm: the cell size (and the voxels' height).
        shape: cells along x and y.
        table_z: the table top.
        settings: the ``height_map`` settings.
        ceiling_z: the voxels reach up to here (a point above counts in the highest voxel).
        top: per-cell top z (NaN where unknown).
        known: per-cell: some frame has seen its surface (a point fell in it).
        over_lo: per cell, the underside of the top run where a free gap below it was seen (NaN: solid to the
            table, or nothing above the table).
        base_top: per cell, the top of what stands below that gap (the table top when nothing does).
        extent: per cell (x min, x max, y min, y max) of the points that made it occupied (NaN: the whole cell).
    """

    origin_xy: tuple[float, float]
    cell_mm: float
    shape: tuple[int, int]
    table_z: float
    settings: HeightMapSettings
    ceiling_z: float = 500.0
    top: np.ndarray = field(init=False)
    known: np.ndarray = field(init=False)
    over_lo: np.ndarray = field(init=False)
    base_top: np.ndarray = field(init=False)
    extent: np.ndarray = field(init=False)
    frames: int = 0
    scans: int = 0
    _epoch: np.ndarray = field(init=False, repr=False)
    _ray_cache: Any = field(default=None, init=False, repr=False)
    _solid_cache: Any = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        nx, ny = self.shape
        self.top = np.full(self.shape, np.nan)
        self.known = np.zeros(self.shape, dtype=bool)
        self.over_lo = np.full(self.shape, np.nan)
        self.base_top = np.full(self.shape, self.table_z)
        self._over_raw = np.full(self.shape, np.nan)          # the layers of each column alone (before _widen)
        self._base_raw = np.full(self.shape, self.table_z)
        self.extent = np.full((nx, ny, 4), np.nan)
        self._epoch = np.zeros(self.shape, dtype=int)         # per cell: the scan that last saw its surface
        self._z0 = self.table_z + self.settings.table_band_mm
        self.nz = max(1, math.ceil((self.ceiling_z - self._z0) / self.cell_mm))
        self._vox_epoch = np.zeros((nx, ny, self.nz), dtype=np.int16)   # the scan of a voxel's latest evidence
        self._occ = np.zeros((nx, ny, self.nz), dtype=bool)             # occupied in that scan
        self._vtop = np.full((nx, ny, self.nz), np.nan, dtype=np.float32)   # its min_points-th highest point
        self._ext_epoch = np.zeros(self.shape, dtype=int)
        self._seen_top = self._z0                      # the highest occupied point so far (carving stops above)
        self._floor_ceiling = np.zeros(self.shape)     # per cell: the top (voxels) its frames could carve to
        self._carve_top = 0.0                          # the last frame's carving top (voxels)

    @classmethod
    def for_table(cls, config: Config, table_center_xy: Sequence[float], table_size_xy: Sequence[float],
                  table_z_mm: float) -> HeightMap:
        """The grid over the table top's part inside the workspace's x/y, up to the workspace's ceiling."""
        from arrc_bt.manipulation import manipulation

        s = manipulation(config).height_map
        ws = config.robot.limits.workspace_mm
        (cx, cy), (sx, sy) = table_center_xy, table_size_xy
        x0, x1 = max(ws.x[0], cx - sx / 2), min(ws.x[1], cx + sx / 2)
        y0, y1 = max(ws.y[0], cy - sy / 2), min(ws.y[1], cy + sy / 2)
        n = (max(1, math.ceil((x1 - x0) / s.cell_mm)), max(1, math.ceil((y1 - y0) / s.cell_mm)))
        return cls((x0 + s.cell_mm / 2, y0 + s.cell_mm / 2), float(s.cell_mm), n, float(table_z_mm), s,
                   ceiling_z=float(ws.z[1]))

    # ------------------------------------------------------------------------------------------ input

    def begin_scan(self) -> None:
        """A new scan: the first evidence of each voxel from now on replaces what earlier scans said of it."""
        self.scans += 1

    def add_frame(self, frame: Frame, T_base_cam: np.ndarray, T_base_tcp: np.ndarray,
                  tool_boxes_tcp: Sequence[Box] = (), arm_tubes: Sequence[Tube] = ()) -> int:
        """Fuse one depth frame taken with the camera at ``T_base_cam``; returns how many cells it saw.

        ``tool_boxes_tcp``: boxes in the TCP frame (the gripper, a held object) whose points are the arm's own,
        not the table's; ``arm_tubes``: the arm's links at capture, and a ball round a held object's reach (a tube
        of length 0), as (start, end, radius) in the base frame (:func:`arrc_bt.safety.collision.capture_mask`).
        Both are grown by ``arm_clearance_mm``.
        """
        pts, rays = self._points(frame, T_base_cam)
        keep = self._off_tool(pts, T_base_tcp, tool_boxes_tcp) & self._off_arm(pts, arm_tubes)
        pts, rays = pts[keep], rays[keep]
        if len(pts) == 0:
            return 0
        scan = max(1, self.scans)
        hit_vox, hit_top, cells = self._hits(pts, scan)
        free = self._carve(pts[rays], T_base_cam[:3, 3])
        seen_x, seen_y = np.unravel_index(cells, self.shape)
        self._floor_ceiling[seen_x, seen_y] = np.maximum(self._floor_ceiling[seen_x, seen_y], self._carve_top)
        self._fuse(hit_vox, hit_top, free, scan)
        self._layers(np.unique(np.r_[cells, free // self.nz, hit_vox // self.nz]))
        self._widen()
        self.frames += 1
        return len(cells)

    def _points(self, frame: Frame, T_base_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The frame's valid depth pixels (every ``pixel_stride``-th), as base-frame points (N, 3), and which of
        them carve: about one a cell where they end (``_carve``), the sampled grid thinned in rows and columns
        by the cell's width in pixels at the frame's median depth."""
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
        every = max(1, int(self.cell_mm * float(intr.fx) / max(float(np.median(z)) if len(z) else 1.0, 1.0)
                           / s.pixel_stride))
        rows, cols = np.nonzero(ok)
        return out, (rows % every == 0) & (cols % every == 0)

    def _rays(self, intr: Any) -> tuple[np.ndarray, np.ndarray]:
        """Normalised image coordinates of the sampled pixels (cached per intrinsics)."""
        key = (intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy)
        if self._ray_cache is None or self._ray_cache[0] != key:
            stride = self.settings.pixel_stride
            v, u = np.mgrid[0:intr.height:stride, 0:intr.width:stride]
            self._ray_cache = (key, (u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy)
        return self._ray_cache[1], self._ray_cache[2]

    def _off_tool(self, pts: np.ndarray, T_base_tcp: np.ndarray, boxes: Sequence[Box]) -> np.ndarray:
        """Per point: not inside the gripper's (and a held object's) boxes, grown by ``arm_clearance_mm``."""
        keep = np.ones(len(pts), dtype=bool)
        if not boxes or len(pts) == 0:
            return keep
        pad = self.settings.arm_clearance_mm
        lo = np.min([c - h for c, h in boxes], axis=0) - pad
        hi = np.max([c + h for c, h in boxes], axis=0) + pad
        # only points inside the tool's bounding box in the base frame can be on it (most are the table)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        world = corners @ T_base_tcp[:3, :3].T + T_base_tcp[:3, 3]
        wlo, whi = world.min(axis=0), world.max(axis=0)
        near = pts[:, 2] >= wlo[2]
        for axis in (0, 1, 2):
            near &= (pts[:, axis] >= wlo[axis]) & (pts[:, axis] <= whi[axis])
        cand = np.flatnonzero(near)
        if len(cand) == 0:
            return keep
        local = to_frame(pts[cand], T_base_tcp)
        on_tool = np.zeros(len(cand), dtype=bool)
        for centre, half in boxes:
            on_tool |= np.all(np.abs(local - centre) <= half + pad, axis=1)
        keep[cand[on_tool]] = False
        return keep

    def _off_arm(self, pts: np.ndarray, tubes: Sequence[Tube]) -> np.ndarray:
        """Per point: not within a link's radius (plus ``arm_clearance_mm``) of its axis (the arm seen in depth)."""
        keep = np.ones(len(pts), dtype=bool)
        if not tubes or len(pts) == 0:
            return keep
        pad = self.settings.arm_clearance_mm
        low = min(min(a[2], b[2]) - r for a, b, r in tubes) - pad
        cand = np.flatnonzero(pts[:, 2] >= low)          # the links are high above most points
        if len(cand) == 0:
            return keep
        p = pts[cand]
        on_arm = np.zeros(len(cand), dtype=bool)
        for a, b, r in tubes:
            a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            ab = b - a
            t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-9), 0.0, 1.0)
            d2 = np.sum((p - (a + t[:, None] * ab)) ** 2, axis=1)
            on_arm |= d2 <= (r + pad) ** 2
        keep[cand[on_arm]] = False
        return keep

    def _hits(self, pts: np.ndarray, scan: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The voxels this frame's points occupy (flat indices), each one's ``min_points``-th highest point,
        and the flat cells whose surface the frame saw (``min_points`` points, table band included); the cells'
        ``known``/extent are updated here."""
        ix, iy, inside = self._index(pts[:, :2])
        pts, ix, iy = pts[inside], ix[inside], iy[inside]
        cell = np.ravel_multi_index((ix, iy), self.shape) if len(pts) else np.zeros(0, dtype=int)
        n = self.settings.min_points
        seen = np.flatnonzero(np.bincount(cell, minlength=self.known.size) >= n)
        sx, sy = np.unravel_index(seen, self.shape)
        self.known[sx, sy] = True
        fresh = self._epoch[sx, sy] < scan
        self._epoch[sx, sy] = scan
        self.top[sx[fresh], sy[fresh]] = np.nan                   # rebuilt from the voxels below
        above = pts[:, 2] >= self._z0
        if not above.any():
            return np.zeros(0, dtype=int), np.zeros(0), seen
        p, c = pts[above], cell[above]
        iz = np.clip(np.floor((p[:, 2] - self._z0) / self.cell_mm).astype(int), 0, self.nz - 1)
        vox = c * self.nz + iz
        order = np.argsort(vox * 16384.0 - p[:, 2], kind="stable")   # by voxel, then highest first (z < 16 m)
        vox, p, c = vox[order], p[order], c[order]
        starts = np.r_[0, np.flatnonzero(np.diff(vox)) + 1]
        counts = np.diff(np.r_[starts, len(vox)])
        ok = counts >= n
        hit_vox, hit_top = vox[starts[ok]], p[starts[ok] + n - 1, 2]
        member = np.repeat(ok, counts)                             # the points of occupied voxels
        self._grow_extent(p[member], c[member], scan)
        return hit_vox, hit_top, seen

    def _grow_extent(self, p: np.ndarray, cell: np.ndarray, scan: int) -> None:
        """Widen each cell's x/y extent by the points of its occupied voxels (a later scan starts it again)."""
        if len(p) == 0:
            return
        order = np.argsort(cell, kind="stable")
        cell, p = cell[order], p[order]
        starts = np.r_[0, np.flatnonzero(np.diff(cell)) + 1]
        ux, uy = np.unravel_index(cell[starts], self.shape)
        lo_x, hi_x = np.minimum.reduceat(p[:, 0], starts), np.maximum.reduceat(p[:, 0], starts)
        lo_y, hi_y = np.minimum.reduceat(p[:, 1], starts), np.maximum.reduceat(p[:, 1], starts)
        old = self.extent[ux, uy]
        stale = (self._ext_epoch[ux, uy] < scan) | np.isnan(old[:, 0])
        old[stale] = [np.inf, -np.inf, np.inf, -np.inf]
        self.extent[ux, uy] = np.c_[np.minimum(old[:, 0], lo_x), np.maximum(old[:, 1], hi_x),
                                    np.minimum(old[:, 2], lo_y), np.maximum(old[:, 3], hi_y)]
        self._ext_epoch[ux, uy] = scan

    def _carve(self, p: np.ndarray, eye: np.ndarray) -> np.ndarray:
        """Flat indices of the voxels the rays from ``eye`` to ``p`` pass through, up to a cell short of each
        end, within the voxels' height up to the highest thing seen so far (free space above that changes
        nothing); each ray is sampled every ``_CARVE_STEP`` of a cell, in voxel units (float32: a tenth of a micrometre
        is not what a 5 mm voxel needs)."""
        cell = self.cell_mm
        if len(p) == 0:
            return np.zeros(0, dtype=int)
        corner = np.array([self.origin_xy[0] - cell / 2, self.origin_xy[1] - cell / 2, self._z0])
        e = (np.asarray(eye, dtype=float) - corner) / cell                   # the eye, in voxels
        top = min(float(self.nz), (max(self._seen_top, float(p[:, 2].max())) - self._z0) / cell + 1.0)
        self._carve_top = top
        v = (p - corner) / cell - e                                          # each ray, in voxels
        length = np.linalg.norm(v, axis=1)
        vz = np.where(np.abs(v[:, 2]) < 1e-9, 1e-9, v[:, 2])
        s_a, s_b = (top - e[2]) / vz, -e[2] / vz
        s0 = np.clip(np.minimum(s_a, s_b), 0.0, 1.0)
        s1 = np.clip(np.maximum(s_a, s_b), 0.0, 1.0 - 1.0 / np.maximum(length, 1.0))
        step = _CARVE_STEP / np.maximum(length, 1e-9)
        n = np.where(s1 > s0, np.floor((s1 - s0) / step).astype(int) + 1, 0)
        total = int(n.sum())
        if total == 0:
            return np.zeros(0, dtype=int)
        start = (e + s0[:, None] * v).astype(np.float32)
        stride = (step[:, None] * v).astype(np.float32)
        # Each sample's ray values by np.repeat (what indexing by a repeated ray number gives, without the index);
        # k, the sample's number on its ray, in int32 (exact, and a sample count far below 2**31).
        n32 = n.astype(np.int32)
        k = (np.arange(total, dtype=np.int32) - np.repeat(np.cumsum(n32) - n32, n32)).astype(np.float32)
        nx, ny = self.shape
        # int32 voxel indices: exact for every sample inside the map (< size), the only ones kept
        index = np.int32 if self._occ.size < 2**31 else np.int64
        flat = np.zeros(total, dtype=index)
        inside = np.ones(total, dtype=bool)
        for axis, (size, scale) in enumerate(((nx, ny * self.nz), (ny, self.nz), (self.nz, 1))):
            c = np.repeat(start[:, axis], n32) + k * np.repeat(stride[:, axis], n32)   # column by column
            i = c.astype(np.int32)
            inside &= (c >= 0.0) & (i < size)
            flat += i.astype(index, copy=False) * index(scale)
        hit = np.zeros(self._occ.size, dtype=bool)         # a mask, not np.unique: many samples share a voxel
        hit[flat[inside]] = True
        return np.flatnonzero(hit)

    def _fuse(self, hit_vox: np.ndarray, hit_top: np.ndarray, free: np.ndarray, scan: int) -> None:
        """This frame's evidence into the voxels: within a scan occupied wins; a later scan replaces."""
        occ, ep, vtop = self._occ.reshape(-1), self._vox_epoch.reshape(-1), self._vtop.reshape(-1)
        free = free[~np.isin(free, hit_vox, assume_unique=True)]
        stale = ep[free] < scan
        occ[free[stale]] = False
        vtop[free[stale]] = np.nan
        ep[free] = scan
        renew = ep[hit_vox] < scan
        vtop[hit_vox[renew]] = np.nan
        occ[hit_vox] = True
        vtop[hit_vox] = np.fmax(vtop[hit_vox], hit_top)
        ep[hit_vox] = scan
        if len(hit_top):
            self._seen_top = max(self._seen_top, float(hit_top.max()))

    def _layers(self, cells: np.ndarray) -> None:
        """Rebuild the layers (``top``, ``over_lo``, ``base_top``) of the flat ``cells`` from their voxels."""
        if len(cells) == 0:
            return
        cx, cy = np.unravel_index(cells, self.shape)
        nz = min(self.nz, int((self._seen_top - self._z0) // self.cell_mm) + 1)   # nothing occupied above
        occ = self._occ[cx, cy, :nz]                               # (C, nz)
        seen = self._vox_epoch[cx, cy, :nz] > 0
        free = seen & ~occ
        vtop = self._vtop[cx, cy, :nz]
        any_occ = occ.any(axis=1)
        k_top = np.where(any_occ, nz - 1 - np.argmax(occ[:, ::-1], axis=1), -1)
        top = np.where(any_occ, vtop[np.arange(len(cells)), np.maximum(k_top, 0)], np.nan)
        # a gap: the highest voxel j below the top with _MIN_GAP_CELLS free voxels ending at j
        g = _MIN_GAP_CELLS
        run = np.cumsum(free, axis=1)
        window = run - np.c_[np.zeros((len(cells), g), dtype=run.dtype), run[:, :-g]] if nz > g else \
            np.zeros_like(run)
        z_index = np.arange(nz)[None, :]
        gap_ok = (window >= g) & (z_index < k_top[:, None])
        has_gap = gap_ok.any(axis=1)
        j = np.where(has_gap, nz - 1 - np.argmax(gap_ok[:, ::-1], axis=1), -1)
        below = occ & (z_index < (j - g + 1)[:, None])
        any_below = below.any(axis=1) & has_gap
        k_base = np.where(any_below, nz - 1 - np.argmax(below[:, ::-1], axis=1), 0)
        base = np.where(any_below, vtop[np.arange(len(cells)), k_base], self.table_z)
        # the run under a top hit is at least a cell thick: a ray through the free part of a cell an edge only
        # partly fills frees the voxel below that edge's top
        under = np.fmin(self._z0 + (j + 1) * self.cell_mm, top - self.cell_mm)
        self._over_raw[cx, cy] = np.where(has_gap, under, np.nan)
        self._base_raw[cx, cy] = np.where(has_gap, base, self.table_z)
        seen_surface = self.known[cx, cy]
        self.top[cx, cy] = np.where(any_occ, top, np.where(seen_surface, self.table_z, np.nan))
        self.known[cx, cy] |= any_occ
        self.extent[cx[~any_occ], cy[~any_occ]] = np.nan

    def _widen(self) -> None:
        """A gap's base is at least what stands in the eight cells around it (a gap closes where that reaches its
        underside). A ray through the free part of a cell whose edge an object only partly fills frees the
        voxels beside the object, and its few points on the object's top may not occupy a voxel: the object is
        then seen in the next cell only. Under an overhang the free space loses a ring of one cell around what
        stands there; elsewhere nothing changes."""
        gap = np.isfinite(self._over_raw)
        standing = np.where(gap, self._base_raw, np.nan_to_num(self.top, nan=self.table_z))
        padded = np.pad(standing, 1, constant_values=self.table_z)
        nx, ny = self.shape
        around = np.max([padded[1 + dx:1 + dx + nx, 1 + dy:1 + dy + ny] for dx in (-1, 0, 1) for dy in (-1, 0, 1)],
                        axis=0)
        base = np.where(gap, np.maximum(self._base_raw, around), self.table_z)
        open_ = gap & (base < self._over_raw)
        self.over_lo = np.where(open_, self._over_raw, np.nan)
        self.base_top = np.where(open_, base, self.table_z)

    def _index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices of points ``xy`` (N, 2) and whether each lies on the map."""
        ix = np.floor((xy[:, 0] - self.origin_xy[0]) / self.cell_mm + 0.5).astype(int)
        iy = np.floor((xy[:, 1] - self.origin_xy[1]) / self.cell_mm + 0.5).astype(int)
        inside = (ix >= 0) & (ix < self.shape[0]) & (iy >= 0) & (iy < self.shape[1])
        return ix, iy, inside

    # ----------------------------------------------------------------------------------------- output

    def solid_extent(self) -> np.ndarray:
        """:attr:`extent`, each side pushed out to the cell's edge where the neighbour across it is occupied too
        (the surface goes on: the points stop short of the edge by their spacing, not the thing)."""
        key = (self.frames, self.scans)
        if self._solid_cache is not None and self._solid_cache[0] == key:
            return self._solid_cache[1]
        ext = self.extent.copy()
        occ = np.isfinite(ext[..., 0])
        gx, gy = self.cell_centres()
        h = self.cell_mm / 2
        for side, (centre, sign, axis) in enumerate(((gx, -1, 0), (gx, 1, 0), (gy, -1, 1), (gy, 1, 1))):
            across = np.zeros_like(occ)
            src = [slice(None), slice(None)]
            dst = [slice(None), slice(None)]
            src[axis], dst[axis] = (slice(None, -1), slice(1, None)) if sign < 0 else (slice(1, None), slice(None, -1))
            across[tuple(dst)] = occ[tuple(src)]
            ext[..., side] = np.where(occ & across, centre + sign * h, ext[..., side])
        self._solid_cache = (key, ext)
        return ext

    def top_unseen(self) -> np.ndarray:
        """Per cell: no look has seen the column's top from above. A cell no point fell in, or a cell whose only
        evidence is its floor, seen by a slanting ray from the side (under a shelf's plate edge), while the voxels
        above that floor stayed unseen: not even a gap's worth (``_MIN_GAP_CELLS`` voxels) of the column right
        above the floor was seen free before two unseen voxels in a row, though its frames could carve higher (the
        highest thing seen by then). The rays to a floor seen from above, and to the cells beyond it, carve the
        space just above it; a view under a plate's edge reaches the floor but barely the space above it. A map no
        frame went into (its layers written directly, as tests do) knows no voxels: only its unknown cells count.
        Cached per frame."""
        if not self.frames:
            return ~self.known
        key = (self.frames, self.scans)
        cache = getattr(self, "_unseen_cache", None)
        if cache is not None and cache[0] == key:
            return cache[1]
        out = ~self.known
        floor = self.known & ~self._occ.any(axis=2)
        ceiling = np.floor(self._floor_ceiling[floor])              # per column: how high its rays could carve
        if floor.any() and ceiling.max() > _MIN_GAP_CELLS:
            k = np.arange(self.nz)[None, :]
            unseen = (self._vox_epoch[floor] <= 0) & (k < ceiling[:, None])
            pair = unseen[:, :-1] & unseen[:, 1:]
            reach = np.where(pair.any(axis=1), np.argmax(pair, axis=1), ceiling)
            out[floor] = (ceiling > _MIN_GAP_CELLS) & (reach < _MIN_GAP_CELLS)
        self._unseen_cache = (key, out)
        return out

    def with_unseen_solid(self, keep: np.ndarray | None = None) -> HeightMap:
        """A copy in which every column whose top no look saw (:meth:`top_unseen`; ``keep`` cells left as they
        are) is solid from the table to the ceiling: the conservative reading a choice between moves may prefer
        (a grasp whose tool passes through nothing unseen), never the check's own, which would then refuse every
        move near a part of the table no look reached."""
        solid = self.top_unseen()
        if keep is not None:
            solid = solid & ~keep
        out = copy.copy(self)
        out.known = self.known | solid
        out.top = np.where(solid, self.ceiling_z, self.top)
        out.over_lo = np.where(solid, np.nan, self.over_lo)
        out.base_top = np.where(solid, self.table_z, self.base_top)
        out.extent = np.where(solid[..., None], np.nan, self.extent)
        out._solid_cache = out._unseen_cache = None
        return out

    @property
    def standing_top(self) -> np.ndarray:
        """Per cell, the top of what stands on the table: the base below a seen gap, else the top (NaN unknown)."""
        return np.where(np.isfinite(self.over_lo), self.base_top, self.top)

    def sight_blocked(self, eye: Sequence[float], points: np.ndarray, allow_mm: float = 0.0,
                      surface_mm: float | None = None) -> np.ndarray:
        """Per point (N, 3): whether what the map knows stands between the camera at ``eye`` and it.

        Each segment is sampled half a cell apart where it is below the highest known top. A sample is blocked
        in a known column over ``[table, top]``, or, where a gap was seen under an overhang, over ``[table,
        base_top]`` and ``[over_lo, top]``; unknown columns block nothing, nor does a solid topping out within
        ``allow_mm`` of the point's own height (the point's own object tops out at it, within the depth's noise).
        With ``surface_mm`` a column with no seen gap counts solid only that far below its top: what a view
        *might* see under a surface seen from above only (a plate), for choosing views; counting what a view saw
        uses the default (solid). (Read-only query: :mod:`arrc_bt.coverage`.)
        """
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.zeros(len(p), dtype=bool)
        if len(p) == 0 or not self.known.any():
            return out
        e = np.asarray(eye, dtype=float)
        z_max = float(np.nanmax(np.where(self.known, self.top, -np.inf)))
        d = e - p
        rise = np.where(np.abs(d[:, 2]) < 1e-9, 1e-9, d[:, 2])
        t_max = np.where(d[:, 2] > 0, np.clip((z_max - p[:, 2]) / rise, 0.0, 1.0), 1.0)
        t_max = np.where(p[:, 2] > z_max, 0.0, t_max)
        reach = np.linalg.norm(d, axis=1) * t_max
        k = int(min(max(1.0, math.ceil(2.0 * float(reach.max()) / self.cell_mm)), 2000))
        t = t_max[:, None] * (np.arange(k + 1) / k)[None, :]                  # (N, k + 1), from the point
        xyz = p[:, None, :] + t[..., None] * d[:, None, :]
        ix, iy, inside = self._index(xyz[..., :2].reshape(-1, 2))
        ix, iy = np.clip(ix, 0, self.shape[0] - 1), np.clip(iy, 0, self.shape[1] - 1)
        z = xyz[..., 2].reshape(-1)
        own = np.repeat(p[:, 2], k + 1) + allow_mm                              # solids must rise above this
        known = inside & self.known[ix, iy]
        top = np.nan_to_num(self.top[ix, iy], nan=-np.inf)
        under = self.over_lo[ix, iy]
        gap = np.isfinite(under)
        low = np.where(gap, under, self.table_z - 1.0)
        if surface_mm is not None:
            low = np.where(gap, low, np.fmin(top - surface_mm, self._run_bottom()[ix, iy]))
        base = self.base_top[ix, iy]
        upper = (top > own) & (z < top) & (z > low)
        lower = gap & (base > own) & (z < base)
        return (known & (upper | lower)).reshape(len(p), k + 1).any(axis=1)

    def _run_bottom(self) -> np.ndarray:
        """Per cell, the bottom of the lowest occupied voxel joined to the top by occupied or unseen voxels: how
        far down a surface is known solid (a wall seen from the side, not a plate seen from above); NaN where
        nothing is occupied. Cached per frame."""
        key = (self.frames, self.scans)
        cache = getattr(self, "_run_cache", None)
        if cache is not None and cache[0] == key:
            return cache[1]
        seen = self._vox_epoch > 0
        occ, free = self._occ & seen, seen & ~self._occ
        k = np.arange(self.nz)
        k_top = np.where(occ.any(axis=2), np.max(np.where(occ, k, -1), axis=2), -1)
        k_free = np.max(np.where(free & (k < k_top[..., None]), k, -1), axis=2)
        k_low = np.min(np.where(occ & (k > k_free[..., None]), k, self.nz), axis=2)
        out = np.where(k_top >= 0, self._z0 + k_low * self.cell_mm, np.nan)
        self._run_cache = (key, out)
        return out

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
            "overhang_cells": int(np.isfinite(self.over_lo).sum()),
            "free_voxel_fraction": round(float(np.mean((self._vox_epoch > 0) & ~self._occ)), 3),
            "tallest_mm": None if tallest is None else {
                "xy": [round(float(v), 1) for v in tallest[:2]], "top_z": round(float(tallest[2]), 1)},
        }

    def save(self, folder: str | Path) -> list[Path]:
        """``height_map.npz`` (tops, known mask, the layers under overhangs: ``over_lo_z_mm`` and
        ``base_top_z_mm``, each cell's occupied ``extent_xy_mm``, grid origin and cell) and ``height_map.png``
        (black: unknown, dark to bright: table to the tallest top, x down the image, y across) in ``folder``."""
        folder = Path(folder)
        npz, png = folder / "height_map.npz", folder / "height_map.png"
        np.savez_compressed(npz, top_z_mm=self.top, known=self.known, origin_xy_mm=np.asarray(self.origin_xy),
                            cell_mm=self.cell_mm, table_z_mm=self.table_z, over_lo_z_mm=self.over_lo,
                            base_top_z_mm=self.base_top, extent_xy_mm=self.extent)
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
