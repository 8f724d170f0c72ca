"""Navigation for a kitchen layout: occupancy grid, free cells, interaction cells, BFS distances.

The grid has ``CELL_SIZE`` cells starting at the room corner (0, 0); cell (i, j) has its centre at
``((i + 0.5) * CELL_SIZE, (j + 0.5) * CELL_SIZE)``. A cell is blocked when its centre lies within
``CLEARANCE`` of a wall or of the footprint of any floor-standing geometry (a box whose bottom is
below ``WALL_MOUNT_MIN_Z``; wall cabinets and a wall microwave hang higher and do not block).
Only the largest 4-connected component of free cells is kept: cells outside it are marked blocked,
so every free cell reaches every other one and ``cell_dist`` never holds ``UNREACHABLE``.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np

from benchmark.kitchens.kitchen import CELL_SIZE, UNREACHABLE

CLEARANCE = 0.15  # a cell centre closer than this to a footprint or wall is blocked (m)
WALL_MOUNT_MIN_Z = 1.3  # geometry whose bottom is at or above this height does not block (m)
# Interaction cells: preferred distance in front of the fixture's front face, and the limits.
FRONT_PREFERRED = 0.3
FRONT_MIN = 0.05
FRONT_MAX = 1.25
LATERAL_SLACK = 0.2

_NEIGHBOURS = ((1, 0), (-1, 0), (0, 1), (0, -1))


@dataclasses.dataclass(frozen=True)
class NavGrid:
    """The occupancy grid and its free cells (largest component only)."""

    blocked: np.ndarray  # bool [nx, ny]
    cell_ij: np.ndarray  # int32 [n_cells, 2], row-major (i, then j) order
    cell_xy: np.ndarray  # float64 [n_cells, 2]
    cell_index: np.ndarray  # int32 [nx, ny], -1 where blocked


def grid_shape(room_size: np.ndarray) -> tuple[int, int]:
    """Number of whole cells along x and y."""
    nx, ny = (int(np.floor(float(s) / CELL_SIZE + 1e-9)) for s in room_size)
    return nx, ny


def cell_centres(nx: int, ny: int) -> np.ndarray:
    """float64 [nx, ny, 2] world xy of every cell centre."""
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    return np.stack([(ii + 0.5) * CELL_SIZE, (jj + 0.5) * CELL_SIZE], axis=-1)


def occupancy(room_size: np.ndarray, footprints: np.ndarray) -> np.ndarray:
    """bool [nx, ny]: True where a cell centre is within CLEARANCE of a wall or a footprint.

    ``footprints`` is float [k, 4] rows of (xmin, ymin, xmax, ymax).
    """
    nx, ny = grid_shape(room_size)
    c = cell_centres(nx, ny)
    x, y = c[..., 0], c[..., 1]
    sx, sy = float(room_size[0]), float(room_size[1])
    blocked = np.minimum(np.minimum(x, sx - x), np.minimum(y, sy - y)) <= CLEARANCE
    if len(footprints):
        fp = np.asarray(footprints, dtype=np.float64)
        dx = np.maximum(np.maximum(fp[:, 0] - x[..., None], x[..., None] - fp[:, 2]), 0.0)
        dy = np.maximum(np.maximum(fp[:, 1] - y[..., None], y[..., None] - fp[:, 3]), 0.0)
        blocked |= (np.hypot(dx, dy) <= CLEARANCE).any(axis=-1)
    return blocked


def largest_component(free: np.ndarray) -> np.ndarray:
    """bool mask of the largest 4-connected component of ``free`` (ties: first in row-major)."""
    nx, ny = free.shape
    label = np.full(free.shape, -1, dtype=np.int32)
    sizes: list[int] = []
    for i0, j0 in np.argwhere(free):
        if label[i0, j0] >= 0:
            continue
        lab = len(sizes)
        label[i0, j0] = lab
        queue = deque([(int(i0), int(j0))])
        size = 0
        while queue:
            i, j = queue.popleft()
            size += 1
            for di, dj in _NEIGHBOURS:
                a, b = i + di, j + dj
                if 0 <= a < nx and 0 <= b < ny and free[a, b] and label[a, b] < 0:
                    label[a, b] = lab
                    queue.append((a, b))
        sizes.append(size)
    if not sizes:
        return np.zeros_like(free)
    return label == int(np.argmax(sizes))


def make_grid(room_size: np.ndarray, footprints: np.ndarray) -> NavGrid:
    """Occupancy grid keeping only the largest free component."""
    raw = occupancy(room_size, footprints)
    keep = largest_component(~raw)
    blocked = ~keep
    cell_ij = np.argwhere(keep).astype(np.int32)
    cell_xy = (cell_ij.astype(np.float64) + 0.5) * CELL_SIZE
    cell_index = np.full(blocked.shape, -1, dtype=np.int32)
    cell_index[cell_ij[:, 0], cell_ij[:, 1]] = np.arange(len(cell_ij), dtype=np.int32)
    return NavGrid(blocked=blocked, cell_ij=cell_ij, cell_xy=cell_xy, cell_index=cell_index)


def interaction_cell(
    cell_xy: np.ndarray, centre_xy: np.ndarray, half_xy: np.ndarray, yaw: float
) -> int:
    """Free cell an agent stands on to use a fixture, or -1 if there is none.

    Among cells in front of the fixture's front face (along ``yaw``), between FRONT_MIN and
    FRONT_MAX metres away and laterally within its width (+ LATERAL_SLACK), the one closest to the
    point FRONT_PREFERRED in front of the middle of the front face.
    """
    fwd = np.round([np.cos(yaw), np.sin(yaw)], 6)
    lat = np.array([-fwd[1], fwd[0]])
    half_f = float(np.abs(fwd) @ half_xy)
    half_l = float(np.abs(lat) @ half_xy)
    rel = cell_xy - (np.asarray(centre_xy) + fwd * half_f)
    t = rel @ fwd
    lo = rel @ lat
    ok = (t > FRONT_MIN) & (t <= FRONT_MAX) & (np.abs(lo) <= half_l + LATERAL_SLACK)
    if not ok.any():
        return -1
    score = np.where(ok, np.round(np.hypot(t - FRONT_PREFERRED, lo), 6), np.inf)
    return int(np.argmin(score))


def bfs_distances(grid: NavGrid) -> np.ndarray:
    """uint8 [n_cells, n_cells] 4-connected shortest path lengths (UNREACHABLE = no path).

    All sources expand at once: one boolean frontier plane per source cell, shifted four ways.
    """
    free = ~grid.blocked
    n = len(grid.cell_ij)
    nx, ny = free.shape
    src = np.arange(n)
    dist = np.full((n, nx, ny), UNREACHABLE, dtype=np.uint8)
    frontier = np.zeros((n, nx, ny), dtype=bool)
    frontier[src, grid.cell_ij[:, 0], grid.cell_ij[:, 1]] = True
    dist[frontier] = 0
    reached = frontier.copy()
    step = 0
    while frontier.any():
        step += 1
        if step >= UNREACHABLE:
            raise ValueError("grid path longer than uint8 distances allow")
        nxt = np.zeros_like(frontier)
        nxt[:, 1:, :] |= frontier[:, :-1, :]
        nxt[:, :-1, :] |= frontier[:, 1:, :]
        nxt[:, :, 1:] |= frontier[:, :, :-1]
        nxt[:, :, :-1] |= frontier[:, :, 1:]
        nxt &= free[None] & ~reached
        dist[nxt] = step
        reached |= nxt
        frontier = nxt
    return np.ascontiguousarray(dist[:, grid.cell_ij[:, 0], grid.cell_ij[:, 1]])
