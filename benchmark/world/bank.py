"""`KitchenBank`: many kitchens' static tables stacked into padded device arrays.

The kernel never copies a kitchen's big tables into the per-episode state; it gathers single entries
from the bank with the episode's bank row, so `vmap` over thousands of episodes of mixed kitchens
costs one small gather per lookup.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np
from flax import struct

from benchmark import catalogue as cat
from benchmark.kitchens.kitchen import UNREACHABLE, Kitchen

MAX_COUNTERS = 4  # CounterTops per kitchen (the generator makes 2-3)


def _round_up(n: int, m: int = 32) -> int:
    return max(m, -(-n // m) * m)


@struct.dataclass
class KitchenBank:
    """Padded per-kitchen tables; the leading axis is the bank row."""

    kitchen_ids: jnp.ndarray  # int32 [K]
    entity_type: jnp.ndarray  # int32 [K, N]
    fixture_pos: jnp.ndarray  # float32 [K, F, 3]
    interaction_cell: jnp.ndarray  # int32 [K, F]
    spot_pos: jnp.ndarray  # float32 [K, F, S, 3]
    n_spots: jnp.ndarray  # int32 [K, F]
    spot_loc: jnp.ndarray  # int32 [K, F, S]
    cell_xy: jnp.ndarray  # float32 [K, C, 2]
    n_cells: jnp.ndarray  # int32 [K]
    cell_dist: jnp.ndarray  # uint8 [K, C, C]
    los_cell_loc: jnp.ndarray  # bool [K, C, L]
    los_cell_cell: jnp.ndarray  # bool [K, C, C]
    counter_mask: jnp.ndarray  # bool [K, F] fixtures where the main agent puts things down
    counter_slots: jnp.ndarray  # int32 [K, MAX_COUNTERS] the same as a padded list (-1 = none)

    @property
    def size(self) -> int:
        return int(self.kitchen_ids.shape[0])

    def row_of(self, kitchen_id: int) -> int:
        ids = np.asarray(self.kitchen_ids)
        hits = np.flatnonzero(ids == int(kitchen_id))
        if hits.size == 0:
            raise ValueError(
                f"kitchen {kitchen_id} is not in this environment's bank; it holds "
                f"{sorted(ids.tolist())}"
            )
        return int(hits[0])


def build_bank(kitchens: Sequence[Kitchen]) -> KitchenBank:
    """Stack kitchens (padding cells and locations to a common, rounded-up size)."""
    if not kitchens:
        raise ValueError("a kitchen bank needs at least one kitchen")
    K = len(kitchens)
    C = _round_up(max(k.n_cells for k in kitchens))
    L = _round_up(max(k.n_locs for k in kitchens))
    F = cat.MAX_FIXTURES
    cell_xy = np.zeros((K, C, 2), np.float32)
    cell_dist = np.full((K, C, C), UNREACHABLE, np.uint8)
    los_cl = np.zeros((K, C, L), bool)
    los_cc = np.zeros((K, C, C), bool)
    counter = np.zeros((K, F), bool)
    counter_slots = np.full((K, MAX_COUNTERS), -1, np.int32)
    for i, k in enumerate(kitchens):
        n, nl = k.n_cells, k.n_locs
        cell_xy[i, :n] = k.cell_xy
        cell_dist[i, :n, :n] = k.cell_dist
        los_cl[i, :n, :nl] = k.los_cell_loc
        los_cc[i, :n, :n] = k.los_cell_cell
        counter[i] = k.entity_type[:F] == cat.TYPE_ID["CounterTop"]
        slots = np.flatnonzero(counter[i])
        if len(slots) > MAX_COUNTERS:
            raise ValueError(f"kitchen {k.seed} has {len(slots)} CounterTops (> {MAX_COUNTERS})")
        counter_slots[i, : len(slots)] = slots
    stack = lambda name: np.stack([getattr(k, name) for k in kitchens])  # noqa: E731
    return KitchenBank(
        kitchen_ids=jnp.asarray([k.seed for k in kitchens], jnp.int32),
        entity_type=jnp.asarray(stack("entity_type"), jnp.int32),
        fixture_pos=jnp.asarray(stack("fixture_pos"), jnp.float32),
        interaction_cell=jnp.asarray(stack("interaction_cell"), jnp.int32),
        spot_pos=jnp.asarray(stack("spot_pos"), jnp.float32),
        n_spots=jnp.asarray(stack("n_spots"), jnp.int32),
        spot_loc=jnp.asarray(stack("spot_loc"), jnp.int32),
        cell_xy=jnp.asarray(cell_xy),
        n_cells=jnp.asarray([k.n_cells for k in kitchens], jnp.int32),
        cell_dist=jnp.asarray(cell_dist),
        los_cell_loc=jnp.asarray(los_cl),
        los_cell_cell=jnp.asarray(los_cc),
        counter_mask=jnp.asarray(counter),
        counter_slots=jnp.asarray(counter_slots),
    )
