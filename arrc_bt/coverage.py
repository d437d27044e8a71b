"""Which part of the reachable table the camera has looked at, and where to look next.

A search that stops at fixed views misses what lies outside them (a tray at the table's edge), so the scan
keeps a grid of the reachable table (the table top inside the workspace's x/y) and marks, at every look,
the cells the camera could read a tag in: the cell's centre projects into the image at least
``border_px`` inside its edges, no farther than ``max_range_mm`` and no more oblique than ``max_tilt_deg``
(``config/manipulation.yaml`` ``coverage``), at the height of the tags searched for. The scan goes on until
what the plan needs is seen or this map says the table has been covered; the record keeps the fraction
covered and the views taken.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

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
    views: int = 0

    def __post_init__(self) -> None:
        self.cells = np.zeros((0, 3))
        self.seen = np.zeros(0, dtype=bool)
        self.active = np.zeros(0, dtype=bool)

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

    def mark(self, T_base_cam: np.ndarray) -> int:
        """Record one look; returns how many cells it newly covered."""
        new = self.in_view(T_base_cam) & ~self.seen
        self.seen |= new
        self.views += 1
        return int(new.sum())

    @property
    def fraction(self) -> float:
        """The least-covered searched layer's covered fraction (1 with no layer: nothing to search)."""
        layers = np.unique(self.cells[self.active, 2])
        return min((float(self.seen[self.active & (self.cells[:, 2] == z)].mean()) for z in layers), default=1.0)

    @property
    def complete(self) -> bool:
        return self.fraction >= self.settings.enough_fraction

    def best_view(self, candidates: list[np.ndarray], travel_mm: list[float] | None = None) -> int | None:
        """Index of the candidate camera pose covering the most cells not yet seen per distance travelled to it
        (``travel_mm``, counted from ``_TRAVEL_SCALE_MM`` on); None when none adds any."""
        gains = np.array([int((self.in_view(T) & ~self.seen & self.active).sum()) for T in candidates], float)
        if not len(gains) or gains.max() == 0:
            return None
        cost = 1.0 + np.asarray(travel_mm if travel_mm is not None else np.zeros(len(gains))) / _TRAVEL_SCALE_MM
        return int(np.argmax(gains / cost))

    def to_json(self) -> dict[str, object]:
        searched = sorted({round(float(z), 1) for z in self.cells[self.active, 2]})
        return {"covered_fraction": round(self.fraction, 3), "heights_mm": searched, "cells": int(self.active.sum()),
                "views": self.views, "uncovered_cells": int((~self.seen & self.active).sum())}


def _axis(lo: float, hi: float, step: float) -> np.ndarray:
    n = max(1, math.ceil((hi - lo) / step))
    return lo + (np.arange(n) + 0.5) * (hi - lo) / n
