"""Which part of the reachable table the camera has looked at, and where to look next.

A search that stops at fixed views misses what lies outside them (a tray at the table's edge), so the scan
keeps a grid of the reachable table (the table top inside the workspace's x/y) and marks, at every look,
the cells the camera could read a tag in: the cell's centre projects into the image at least
``border_px`` inside its edges, no farther than ``max_range_mm`` and no more oblique than ``max_tilt_deg``
(``config/manipulation.yaml`` ``coverage``), at the height of the tags searched for, and the segment from the
camera to the cell is not blocked by what the height map knows (:meth:`HeightMap.sight_blocked
<arrc_bt.height_map.HeightMap.sight_blocked>`): a shelf's plate hides the cells under it from a view from
above, not from a low oblique one that passes under it. A cell a view had in its image but could not see is
**hidden** until some view sees it. The scan goes on until what the plan needs is seen or this map says the
table has been covered; the record keeps the fraction covered, the hidden part and where it is, and the views
taken.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from arrc_bt.config import Config
from arrc_bt.manipulation import CoverageSettings, manipulation

#: two search heights closer than this share one layer of the map (mm)
_SAME_LAYER_MM = 10.0
#: a view this far away is worth half one next to the arm that covers as much (mm)
_TRAVEL_SCALE_MM = 250.0


@dataclass
class CoverageMap:
    """Cells of the reachable table (base frame, mm) at the heights searched, and whether a look covered each.

    A tag on a tall object (a bottle's cap, 250 mm up) falls out of a view that covers the table top under
    it, so coverage is kept per height: one layer of the same grid per tag height the search is for.
    """

    grid_xy: np.ndarray
    settings: CoverageSettings
    intrinsics: tuple[float, float, float, float, int, int]      # fx, fy, cx, cy, width, height
    cells: np.ndarray = field(init=False)                        # (N, 3) cell centres of every layer
    seen: np.ndarray = field(init=False)
    active: np.ndarray = field(init=False)                       # the cells of the layers searched now
    blocked: np.ndarray = field(init=False)                      # some look had it in view, blocked
    views: int = 0
    #: what stands on the table (:class:`arrc_bt.height_map.HeightMap`); None: nothing blocks a view
    sight: Any = None
    #: a cell's own object tops out at it, within the depth's noise and the collision margin (mm)
    allow_mm: float = 0.0
    #: the scan step whose looks these are (the arc scan after its step's sweep goes on from the sweep's map)
    owner: object = None

    def __post_init__(self) -> None:
        self.cells = np.zeros((0, 3))
        self.seen = np.zeros(0, dtype=bool)
        self.active = np.zeros(0, dtype=bool)
        self.blocked = np.zeros(0, dtype=bool)

    @classmethod
    def for_table(cls, config: Config, table_center_xy: tuple[float, float], table_size_xy: tuple[float, float],
                  heights_mm: tuple[float, ...] = ()) -> CoverageMap:
        """The grid over the table top's part inside the workspace's x/y, with a layer at each height."""
        s = manipulation(config).coverage
        ws = config.robot.limits.workspace_mm
        (cx, cy), (sx, sy) = table_center_xy, table_size_xy
        xs = _axis(max(ws.x[0], cx - sx / 2), min(ws.x[1], cx + sx / 2), s.cell_mm)
        ys = _axis(max(ws.y[0], cy - sy / 2), min(ws.y[1], cy + sy / 2), s.cell_mm)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        i = config.camera.intrinsics
        out = cls(np.c_[gx.ravel(), gy.ravel()], s, (i.fx, i.fy, i.cx, i.cy, i.width, i.height))
        out.focus(heights_mm)
        return out

    @property
    def heights_mm(self) -> list[float]:
        return sorted({round(float(z), 1) for z in self.cells[:, 2]})

    def focus(self, heights_mm: Iterable[float]) -> None:
        """Search at these heights from now on (a layer within ``_SAME_LAYER_MM`` of a kept one is that one;
        what earlier looks covered in it stays covered)."""
        heights = list(heights_mm)
        for z_mm in heights:
            if not any(abs(z - z_mm) < _SAME_LAYER_MM for z in self.heights_mm):
                layer = np.c_[self.grid_xy, np.full(len(self.grid_xy), float(z_mm))]
                self.cells = np.vstack([self.cells, layer])
                self.seen = np.concatenate([self.seen, np.zeros(len(layer), dtype=bool)])
                self.blocked = np.concatenate([self.blocked, np.zeros(len(layer), dtype=bool)])
        self.active = np.zeros(len(self.cells), dtype=bool)
        for z_mm in heights:
            self.active |= np.abs(self.cells[:, 2] - z_mm) < _SAME_LAYER_MM

    def in_view(self, T_base_cam: np.ndarray) -> np.ndarray:
        """The cells a camera at ``T_base_cam`` (optical frame, mm) reads: mask over the cells."""
        s = self.settings
        fx, fy, cx, cy, w, h = self.intrinsics
        ray = self.cells - T_base_cam[:3, 3]
        cam = ray @ T_base_cam[:3, :3]                   # into the camera frame
        z = cam[:, 2]
        ok = z > 1.0
        u = np.where(ok, fx * cam[:, 0] / np.maximum(z, 1.0) + cx, -1e9)
        v = np.where(ok, fy * cam[:, 1] / np.maximum(z, 1.0) + cy, -1e9)
        b = s.border_px
        ok &= (u >= b) & (u <= w - b) & (v >= b) & (v <= h - b)
        dist = np.linalg.norm(ray, axis=1)
        ok &= dist <= s.max_range_mm
        tilt = np.degrees(np.arccos(np.clip(-ray[:, 2] / np.maximum(dist, 1e-9), -1.0, 1.0)))
        return ok & (tilt <= s.max_tilt_deg)

    def sees(self, T_base_cam: np.ndarray, among: np.ndarray | None = None, choosing: bool = False) -> np.ndarray:
        """The cells of ``among`` (default: all) a camera at ``T_base_cam`` reads with nothing the height map
        knows in the way; ``choosing``: a surface seen only from above counts ``surface_mm`` thin (what the view
        *may* see under a plate)."""
        mask = self.in_view(T_base_cam) & (True if among is None else among)
        if self.sight is None or not mask.any():
            return mask
        idx = np.flatnonzero(mask)
        thin = self.settings.surface_mm if choosing else None
        mask[idx[self.sight.sight_blocked(T_base_cam[:3, 3], self.cells[idx], self.allow_mm, thin)]] = False
        return mask

    def mark(self, T_base_cam: np.ndarray) -> int:
        """Record one look; returns how many cells it newly covered (cells in view but blocked become hidden)."""
        looked = self.in_view(T_base_cam) & ~self.seen
        new = self.sees(T_base_cam, looked)
        self.blocked |= looked & ~new
        self.seen |= new
        self.views += 1
        return int(new.sum())

    @property
    def hidden(self) -> np.ndarray:
        """Searched cells some look had in its image but none could see (mask over the cells)."""
        return self.blocked & ~self.seen & self.active

    def filled(self) -> np.ndarray:
        """Searched cells whose own column the height map knows solid above the layer's height: a tag at that
        height cannot be read there by any view the map can tell from a surface seen from above. (Under a
        plate seen only from above too: the search for a needed object looks further, :meth:`best_view`
        with ``choosing``.)"""
        out = np.zeros(len(self.cells), dtype=bool)
        if self.sight is None:
            return out
        idx = np.flatnonzero(self.active & ~self.seen)
        if len(idx):
            out[idx] = self.sight.sight_blocked(self.cells[idx] + [0.0, 0.0, 1.0], self.cells[idx], self.allow_mm)
        return out

    @property
    def fraction(self) -> float:
        """The least-covered searched layer's covered fraction (1 with no layer: nothing to search)."""
        return self._least(self.seen)

    @property
    def complete(self) -> bool:
        """The searched layers are covered, leaving out what stands above their height (a tall neighbour's own
        cells are not part of a lower layer that any view could cover)."""
        return self._least(self.seen | self.filled()) >= self.settings.enough_fraction

    def _least(self, mask: np.ndarray) -> float:
        layers = np.unique(self.cells[self.active, 2])
        return min((float(mask[self.active & (self.cells[:, 2] == z)].mean()) for z in layers), default=1.0)

    def gains(self, candidates: list[np.ndarray], choosing: bool = False, among: np.ndarray | None = None
              ) -> np.ndarray:
        """How many searched cells not yet seen (of ``among``: e.g. the hidden ones) each candidate camera pose
        would add."""
        todo = ~self.seen & self.active & (True if among is None else among)
        return np.array([int(self.sees(T, todo, choosing).sum()) for T in candidates], float)

    def best_view(self, candidates: list[np.ndarray], travel_mm: list[float] | None = None,
                  choosing: bool = False, min_cells: int = 1) -> int | None:
        """Index of the candidate camera pose covering the most cells not yet seen per distance travelled to it
        (``travel_mm``, counted from ``_TRAVEL_SCALE_MM`` on); None when none adds ``min_cells``."""
        gains = self.gains(candidates, choosing)
        if not len(gains) or gains.max() < max(1, min_cells):
            return None
        cost = 1.0 + np.asarray(travel_mm if travel_mm is not None else np.zeros(len(gains))) / _TRAVEL_SCALE_MM
        return int(np.argmax(np.where(gains >= max(1, min_cells), gains, 0.0) / cost))

    def hidden_areas(self) -> list[dict[str, object]]:
        """The hidden cells as 8-connected areas of one layer, largest first: share of the layer, centre (mm),
        and whether the height map has something standing over them (under an overhang) or not (behind)."""
        out = []
        filled = self.filled()
        for z in np.unique(self.cells[self.active, 2]):
            layer = self.active & (self.cells[:, 2] == z)
            for group in _groups(np.flatnonzero(self.hidden & layer), self.cells[:, :2]):
                xy = self.cells[group, :2].mean(axis=0)
                out.append({"fraction": len(group) / max(1, int(layer.sum())), "cells": len(group),
                            "xy_mm": [round(float(xy[0])), round(float(xy[1]))], "z_mm": round(float(z), 1),
                            "under": bool(filled[group].mean() >= 0.5)})
        return sorted(out, key=lambda a: -a["cells"])

    def hidden_note(self) -> str:
        """'; 3 % hidden under an overhang at (452, 40) mm that no reachable view sees' (or '')."""
        areas = [a for a in self.hidden_areas() if a["cells"] >= max(1, self.settings.min_new_cells)]
        if not areas:
            return ""
        a = areas[0]
        where = "under an overhang" if a["under"] else "behind what stands there"
        x, y = a["xy_mm"]
        more = f" (and {len(areas) - 1} smaller hidden areas)" if len(areas) > 1 else ""
        return f"; {100 * a['fraction']:.0f} % hidden {where} at ({x}, {y}) mm that no reachable view sees{more}"

    def to_json(self) -> dict[str, object]:
        searched = sorted({round(float(z), 1) for z in self.cells[self.active, 2]})
        hidden = self.hidden
        return {"covered_fraction": round(self.fraction, 3), "heights_mm": searched, "cells": int(self.active.sum()),
                "views": self.views, "uncovered_cells": int((~self.seen & self.active).sum()),
                "hidden_cells": int(hidden.sum()),
                "hidden_fraction": round(float(hidden.sum()) / max(1, int(self.active.sum())), 3),
                "hidden_areas": self.hidden_areas()[:5]}


def _axis(lo: float, hi: float, step: float) -> np.ndarray:
    n = max(1, math.ceil((hi - lo) / step))
    return lo + (np.arange(n) + 0.5) * (hi - lo) / n


def _groups(idx: np.ndarray, xy: np.ndarray) -> list[np.ndarray]:
    """The cells ``idx`` (of the grid whose centres are ``xy``) split into 8-connected groups."""
    if len(idx) == 0:
        return []
    col = np.searchsorted(np.unique(xy[:, 0]), xy[idx, 0])
    row = np.searchsorted(np.unique(xy[:, 1]), xy[idx, 1])
    key = {(int(i), int(j)): k for k, i, j in zip(idx, col, row)}
    left, groups = set(key), []
    while left:
        stack, group = [left.pop()], []
        while stack:
            i, j = stack.pop()
            group.append(key[(i, j)])
            for n in ((i + a, j + b) for a in (-1, 0, 1) for b in (-1, 0, 1)):
                if n in left:
                    left.remove(n)
                    stack.append(n)
        groups.append(np.array(sorted(group)))
    return groups
