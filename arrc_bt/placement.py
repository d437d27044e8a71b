"""Free space in a container: where a held object fits beside what is already there.

With the container empty a placement is centred (``PLACE_ON``'s :func:`~arrc_bt.actions.place_on.fit_in`).
With objects already in it ("put the bottle and the box on the tray": the box must not be lowered onto the
bottle), the footprint of the held object is searched over a grid of positions (``config/manipulation.yaml``
``placement.cell_mm``) and the placement yaws, and ranked by its clearance: the least of its margin to the
walls and its gap to every object the world model sees inside the container. A placement is free when that
clearance is at least ``placement.gap_mm``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Occupant:
    """An object standing in the container: its footprint rectangle in the container frame."""

    label: str
    centre: np.ndarray          # (2,) mm
    rotation: np.ndarray        # (2, 2): its x/y axes in the container frame
    half: np.ndarray            # (2,) half sizes, mm

    def corners(self) -> np.ndarray:
        signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
        return self.centre + (signs * self.half) @ self.rotation.T


@dataclass(frozen=True)
class Spot:
    """A placement: the footprint centre's position in the container frame, the TCP yaw, the clearance."""

    xy: np.ndarray
    yaw: float
    clearance_mm: float


def occupant(label: str, T_dest_obj: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Occupant:
    """The footprint (object-frame bounds ``lo``/``hi``) of an object at ``T_dest_obj`` in the container frame."""
    centre = T_dest_obj[:2, :2] @ ((lo[:2] + hi[:2]) / 2.0) + T_dest_obj[:2, 3]
    return Occupant(label, centre, T_dest_obj[:2, :2].copy(), (hi[:2] - lo[:2]) / 2.0)


def inside(occ: Occupant, half_inner: np.ndarray) -> bool:
    """Whether any of its footprint lies inside the container's inner rectangle."""
    return bool((np.abs(occ.corners()) <= half_inner).all(axis=1).any() or (np.abs(occ.centre) <= half_inner).all())


def free_spots(footprints: list[tuple[float, np.ndarray]], half_inner: np.ndarray, occupants: list[Occupant],
               cell_mm: float, pack: float | None = None) -> list[Spot]:
    """Placements ranked by clearance, best first; with ``pack`` (a clearance), the spots with at least that
    clearance ranked by how far along the container's long side they sit (leaving its other end free).

    Args:
        footprints: per candidate TCP yaw, the held footprint's corners (4, 2) relative to its centre, in the
            container frame.
        half_inner: half the container's inner size.
        occupants: what already stands in it.
        cell_mm: the grid pitch of footprint centres.
    """
    xs = np.arange(-half_inner[0], half_inner[0] + 1e-9, cell_mm)
    ys = np.arange(-half_inner[1], half_inner[1] + 1e-9, cell_mm)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    spots: list[Spot] = []
    for yaw, corners in footprints:
        at = corners[None, :, :] + grid[:, None, :]                        # (M, 4, 2)
        clearance = np.min(half_inner - np.abs(at), axis=(1, 2))            # to the walls
        edge = _edge_points(corners)
        for occ in occupants:
            clearance = np.minimum(clearance, _gap(grid, edge, corners, occ))
        if pack is not None and (clearance >= pack).any():
            long_axis = int(np.argmax(half_inner))
            k = int(np.argmax(np.where(clearance >= pack, np.abs(grid[:, long_axis]), -np.inf)))
        else:                                   # equal clearance: the spot nearer the middle
            k = int(np.argmax(np.round(clearance, 0) - 1e-3 * np.linalg.norm(grid, axis=1)))
        spots.append(Spot(grid[k], yaw, float(clearance[k])))
    if pack is not None:
        long_axis = int(np.argmax(half_inner))
        return sorted(spots, key=lambda s: (s.clearance_mm < pack, -round(abs(float(s.xy[long_axis])), 0),
                                            -s.clearance_mm))
    return sorted(spots, key=lambda s: -s.clearance_mm)


def _edge_points(corners: np.ndarray, per_edge: int = 8) -> np.ndarray:
    t = np.linspace(0.0, 1.0, per_edge, endpoint=False)[:, None]
    return np.concatenate([corners[i] + t * (corners[(i + 1) % 4] - corners[i]) for i in range(4)])


def _gap(grid: np.ndarray, edge: np.ndarray, corners: np.ndarray, occ: Occupant) -> np.ndarray:
    """Signed gap (mm, negative when they overlap) between the held footprint at each grid position and ``occ``,
    from both outlines sampled (rectangles: the nearest points are on their outlines)."""
    pts = edge[None, :, :] + grid[:, None, :]                               # (M, K, 2) held outline
    local = (pts - occ.centre) @ occ.rotation                               # into the occupant's frame
    d = np.abs(local) - occ.half
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
    signed = np.where((d <= 0).all(axis=-1), d.max(axis=-1), outside)
    held_to_occ = signed.min(axis=1)
    # the occupant's corners inside the held footprint (a small occupant under a large footprint)
    lo, hi = corners.min(axis=0), corners.max(axis=0)                        # the footprint's box (it may be turned)
    oc = occ.corners()[None, :, :] - grid[:, None, :]                       # (M, 4, 2)
    within = ((oc >= lo) & (oc <= hi)).all(axis=-1).any(axis=1)
    return np.where(within, np.minimum(held_to_occ, -1.0), held_to_occ)


def depth_occupants(cells_xy: np.ndarray, cell_mm: float, min_cells: int = 2) -> list[Occupant]:
    """What the depth height map sees standing in the container, as rectangles: the occupied cells (their
    centres, container frame) grouped into 8-connected clusters, each cluster's bounding rectangle grown by half
    a cell. Things with no tag (a sponge put in the tray, an object whose tag is hidden) take space too; a
    cluster smaller than ``min_cells`` is a flying pixel's, not an object's."""
    if len(cells_xy) == 0:
        return []
    idx = np.round((cells_xy - cells_xy.min(axis=0)) / cell_mm).astype(int)
    todo = {tuple(map(int, p)): k for k, p in enumerate(idx)}
    out = []
    while todo:
        seed, _ = todo.popitem()
        group, stack = [seed], [seed]
        while stack:
            i, j = stack.pop()
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    if (i + di, j + dj) in todo:
                        todo.pop((i + di, j + dj))
                        group.append((i + di, j + dj))
                        stack.append((i + di, j + dj))
        if len(group) < min_cells:
            continue
        g = np.asarray(group, float) * cell_mm + cells_xy.min(axis=0)
        lo, hi = g.min(axis=0) - cell_mm / 2, g.max(axis=0) + cell_mm / 2
        centre = (lo + hi) / 2
        out.append(Occupant(f"something seen in depth at ({centre[0]:.0f}, {centre[1]:.0f}) mm in the container",
                            centre, np.eye(2), (hi - lo) / 2))
    return out
