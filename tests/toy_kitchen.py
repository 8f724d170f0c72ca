"""A small hand-made kitchen for rule tests: known heights, open floor, everything in sight.

Real kitchens come from the generator; this one exists so rule tests can state exact geometry.
"""

from __future__ import annotations

import numpy as np

from benchmark import catalogue as cat
from benchmark.kitchens.kitchen import Kitchen

F, S, N = cat.MAX_FIXTURES, cat.MAX_SPOTS, cat.N_SLOTS

# (type, centre xyz, spot heights)
FIXTURES = [
    ("Fridge", (0.3, 3.7, 0.9), [0.35, 0.35, 0.75, 0.75, 1.15, 1.15, 1.45, 1.45]),
    ("Microwave", (1.0, 3.7, 1.05), [0.95]),
    ("CoffeeMachine", (1.6, 3.7, 1.05), [0.95]),
    ("CounterTop", (2.5, 3.7, 0.45), [0.92] * 8),
    ("Cabinet", (2.5, 3.7, 0.4), [0.2, 0.2, 0.4]),
    ("Cabinet", (2.5, 3.8, 1.75), [1.6, 1.6, 1.8]),
    ("Drawer", (3.3, 3.7, 0.7), [0.68, 0.68]),
    ("Sink", (3.7, 2.5, 0.8), [0.8, 0.8]),
    ("StoveBurner", (3.7, 1.5, 0.93), [0.93]),
    ("Toaster", (3.7, 0.5, 1.0), [1.0]),
    ("DiningTable", (1.5, 1.5, 0.75), [0.77] * 8),
]


def toy_kitchen(seed: int = 900) -> Kitchen:
    etype = np.zeros(N, np.int32)
    names = [""] * N
    fpos = np.zeros((F, 3), np.float32)
    spot_pos = np.zeros((F, S, 3), np.float32)
    n_spots = np.zeros(F, np.int32)
    spot_loc = np.full((F, S), -1, np.int32)
    counts: dict[str, int] = {}
    locs = [np.zeros(3, np.float32)] * F
    for f, (name, centre, heights) in enumerate(FIXTURES):
        etype[f] = cat.TYPE_ID[name]
        names[f] = f"{name}_{counts.get(name, 0)}"
        counts[name] = counts.get(name, 0) + 1
        fpos[f] = centre
        locs[f] = np.asarray(centre, np.float32)
        n_spots[f] = len(heights)
        for k, z in enumerate(heights):
            spot_pos[f, k] = (centre[0] + 0.1 * k, centre[1], z)
            spot_loc[f, k] = len(locs)
            locs.append(spot_pos[f, k].copy())
    for i, name in enumerate(cat.OBJECT_TYPES):
        etype[F + i] = cat.TYPE_ID[name]
        names[F + i] = f"{name}_0"
    # 4 x 4 open floor of 1 m cells (the real grid is 0.25 m; the kernel only needs distances).
    ij = np.array([(i, j) for i in range(4) for j in range(4)], np.int32)
    xy = (ij + 0.5).astype(np.float32)
    dist = np.abs(ij[:, None, :] - ij[None, :, :]).sum(-1).astype(np.uint8)
    n_cells, n_locs = len(ij), len(locs)
    inter = np.zeros(F, np.int32)
    for f in range(len(FIXTURES)):
        inter[f] = int(np.argmin(((xy - fpos[f, :2]) ** 2).sum(1)))
    return Kitchen(
        seed=seed,
        shape="toy",
        room_size=np.array([4.0, 4.0], np.float32),
        entity_type=etype,
        entity_name=tuple(names),
        fixture_pos=fpos,
        fixture_half=np.full((F, 3), 0.3, np.float32),
        fixture_yaw=np.zeros(F, np.float32),
        wall_mounted=np.zeros(F, bool),
        interaction_cell=inter,
        spot_pos=spot_pos,
        n_spots=n_spots,
        spot_loc=spot_loc,
        grid_blocked=np.zeros((4, 4), bool),
        cell_ij=ij,
        cell_xy=xy,
        cell_dist=dist,
        loc_pos=np.stack(locs).astype(np.float32),
        los_cell_loc=np.ones((n_cells, n_locs), bool),
        los_cell_cell=np.ones((n_cells, n_cells), bool),
        mjcf_xml="<mujoco/>",
    )
