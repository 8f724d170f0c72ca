"""The `Kitchen` record: everything static and public about one kitchen layout.

A kitchen is produced by the seeded generator (`benchmark.kitchens.generator`) and is the contract
between the kitchens, the world kernel, the physics backend and agents. All arrays are numpy; the
kernel stacks many kitchens into a `KitchenBank` of padded device arrays.

Slot order is fixed per kitchen: fixtures occupy slots ``0 .. n_fixtures-1`` and objects occupy
``MAX_FIXTURES .. MAX_FIXTURES+n_objects-1`` (so a slot index says fixture vs object by itself).
Unused slots are padding (type id 0).

Locations are points that line of sight is computed to: one per fixture (its centre, index = fixture
slot) followed by one per fixture placement spot (``spot_loc``).
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

from benchmark import catalogue as cat

# Version of the kitchen generator: bump it (and regenerate pinned_digests.json) whenever a change
# alters any generated kitchen. Here, not in the generator, so loading cached kitchens needs no MuJoCo.
GENERATOR_VERSION = 1
CELL_SIZE = 0.25  # metres per navigation grid cell
EYE_HEIGHT = 1.5  # agents' eye height for line of sight (m)
BODY_HEIGHT = 1.2  # where an agent's body is looked at (m)
UNREACHABLE = 255  # cell_dist value for no path


@dataclasses.dataclass(frozen=True, eq=False)
class Kitchen:
    """Static, public description of a kitchen (see the module docstring for slot conventions)."""

    seed: int
    shape: str  # counter-run shape: "galley", "L", "U" or "island"
    room_size: np.ndarray  # float32 [2] (x extent, y extent) in metres; the room spans [0, size]
    # Entities, over N_SLOTS slots.
    entity_type: np.ndarray  # int32 [N_SLOTS] catalogue type id, 0 = empty slot
    entity_name: tuple[str, ...]  # [N_SLOTS] unique names, e.g. "Cabinet_2", "Apple_0"; "" = empty
    # Fixtures, over MAX_FIXTURES (rows >= n_fixtures are padding).
    fixture_pos: np.ndarray  # float32 [MAX_FIXTURES, 3] centre of the fixture (m)
    fixture_half: np.ndarray  # float32 [MAX_FIXTURES, 3] half extents of its bounding box (m)
    fixture_yaw: np.ndarray  # float32 [MAX_FIXTURES] direction the fixture's front faces (rad)
    wall_mounted: np.ndarray  # bool [MAX_FIXTURES]
    interaction_cell: (
        np.ndarray
    )  # int32 [MAX_FIXTURES] free-cell index an agent stands on to use it
    spot_pos: np.ndarray  # float32 [MAX_FIXTURES, MAX_SPOTS, 3] world positions of placement spots
    n_spots: np.ndarray  # int32 [MAX_FIXTURES]
    spot_loc: np.ndarray  # int32 [MAX_FIXTURES, MAX_SPOTS] location index of each spot, -1 = none
    # Navigation.
    grid_blocked: np.ndarray  # bool [nx, ny] occupancy grid (True = blocked)
    cell_ij: np.ndarray  # int32 [n_cells, 2] grid indices of the free cells
    cell_xy: np.ndarray  # float32 [n_cells, 2] world xy of free-cell centres
    cell_dist: np.ndarray  # uint8 [n_cells, n_cells] 4-connected shortest path length in cells
    # Line of sight against the static geometry, by MuJoCo ray casting from eye height.
    loc_pos: np.ndarray  # float32 [n_locs, 3]
    los_cell_loc: np.ndarray  # bool [n_cells, n_locs]
    los_cell_cell: np.ndarray  # bool [n_cells, n_cells] eye at one cell to body at the other
    mjcf_xml: str  # static MJCF of the kitchen (fixture geometry, spots as sites)

    @property
    def n_fixtures(self) -> int:
        return int((self.entity_type[: cat.MAX_FIXTURES] != 0).sum())

    @property
    def n_objects(self) -> int:
        return int((self.entity_type[cat.MAX_FIXTURES :] != 0).sum())

    @property
    def n_cells(self) -> int:
        return int(self.cell_xy.shape[0])

    @property
    def n_locs(self) -> int:
        return int(self.loc_pos.shape[0])

    def slots_of_type(self, name: str) -> list[int]:
        """Slots holding instances of a type, in slot order."""
        tid = cat.type_id(name)
        return [int(i) for i in np.flatnonzero(self.entity_type == tid)]

    def arrays(self) -> dict[str, np.ndarray]:
        """All array fields by name (used for caching and digests)."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name), np.ndarray)
        }

    def digest(self) -> str:
        """sha256 over every field: equal digests mean byte-identical kitchens."""
        h = hashlib.sha256()
        h.update(f"{self.seed}|{self.shape}|".encode())
        h.update("\x00".join(self.entity_name).encode())
        for name, arr in sorted(self.arrays().items()):
            h.update(name.encode())
            h.update(str(arr.dtype).encode())
            h.update(str(arr.shape).encode())
            h.update(np.ascontiguousarray(arr).tobytes())
        h.update(self.mjcf_xml.encode())
        return h.hexdigest()
