"""Seeded procedural kitchen generator: `generate_layout(seed)` and `build_kitchen(seed)`.

Everything is a pure function of the seed (one ``np.random.default_rng(seed)`` stream, no global
state), so the same seed gives a byte-identical `Kitchen` (`Kitchen.digest()`), MJCF text included.

A layout is a rectangular room with counter runs along its walls (``galley``: two opposite walls,
``L``: two adjacent walls, ``U``: three walls, ``island``: one wall plus a free-standing island),
made of 0.6 m modules (fridge, sink, stove, plain counter, appliance counter), with cabinets and
drawers under the worktop, wall cabinets (and possibly the microwave) above it, and optionally a
dining table. Draws that break a rule (fit, >= 14 put-down spots, connected floor, every fixture
reachable) are redrawn from the same stream, which keeps the result deterministic.

Kitchens 0-29 are pinned by ``pinned_digests.json``. Any change to the generator that alters a
kitchen must bump ``GENERATOR_VERSION`` and regenerate that file with
``python -m benchmark.kitchens.generator --write-digests``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from benchmark import catalogue as cat
from benchmark.kitchens import mjcf_builder, navigation, visibility
from benchmark.kitchens.kitchen import GENERATOR_VERSION, Kitchen

PINNED_DIGESTS_PATH = Path(__file__).with_name("pinned_digests.json")
N_PINNED = 30

SHAPES = ("galley", "L", "U", "island")
ROOM_MIN, ROOM_MAX = 4.0, 5.5
MODULE = 0.6  # module width along a run (m)
DEPTH = 0.6  # counter depth (m)
WORKTOP_Z = 0.9  # worktop top surface (m)
WORKTOP_BOTTOM = 0.86
PLINTH_Z = 0.10
CARCASS_FRONT = 0.58  # front face of base units (the worktop overhangs to DEPTH)
DRAWER_Z = 0.64  # boundary between low cabinet and drawer zones
FRIDGE_HEIGHT = 1.8
FRIDGE_SPOT_Z = (0.35, 0.75, 1.15, 1.45)
LOW_CAB_SPOT_Z = (0.15, 0.42)
DRAWER_SPOT_Z = 0.68
SINK_SPOT_Z = 0.80
BURNER_SPOT_Z = 0.93
COUNTER_SPOT_Z = 0.92
COUNTER_SPOT_STEP = 0.3
COFFEE_SPOT_Z = 0.95
TOASTER_SPOT_Z = 1.0
MICROWAVE_FLOOR = 0.06  # microwave cavity spot height above its bottom (m)
MICROWAVE_WALL_SPOT_Z = (1.37, 1.45)  # keeps the bottom >= 1.3 m and the spot <= 1.5 m reach
WALL_CAB_CENTRE_Z = (1.6, 1.9)
WALL_CAB_HALF_Z = 0.3
WALL_CAB_DEPTH = 0.35
TABLE_TOP_Z = 0.75
TABLE_SPOT_Z = 0.77
TABLE_SIZES = ((1.2, 0.8), (1.0, 0.8), (0.9, 0.9), (0.8, 0.8), (1.4, 0.8))
TABLE_CLEARANCE = 0.8  # from any other floor footprint (m)
TABLE_WALL_GAP = 0.6  # from the walls (m)
ISLAND_AISLE = (1.0, 1.3)  # between the wall run's front and the island (m)
ISLAND_END_GAP = 1.0  # free floor beyond each end of the island and behind it (m)
MIN_PUT_SPOTS = 14  # CounterTop + DiningTable spots
MAX_FIXTURES_USED = 22
EXTRA_OBJECT_POOL = ("Apple", "Cup", "Plate", "Bowl", "Tomato", "Egg", "Fork", "Spoon")
MAX_EXTRA_OBJECTS = 4
MAX_ATTEMPTS = 500


# --------------------------------------------------------------------------- layout records


@dataclasses.dataclass(frozen=True)
class Box:
    """An axis-aligned box in world coordinates."""

    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    material: str = "carcass"  # colour key for non-fixture geometry

    @property
    def center(self) -> np.ndarray:
        return (np.asarray(self.lo) + np.asarray(self.hi)) / 2

    @property
    def half(self) -> np.ndarray:
        return (np.asarray(self.hi) - np.asarray(self.lo)) / 2


@dataclasses.dataclass
class FixtureSpec:
    """One fixture: its type, facing, boxes and placement spots (world coordinates)."""

    type: str
    yaw: float
    wall_mounted: bool
    boxes: list[Box]
    spots: list[tuple[float, float, float]]
    name: str = ""

    @property
    def lo(self) -> np.ndarray:
        return np.min([b.lo for b in self.boxes], axis=0)

    @property
    def hi(self) -> np.ndarray:
        return np.max([b.hi for b in self.boxes], axis=0)

    @property
    def center(self) -> np.ndarray:
        return np.round((self.lo + self.hi) / 2, 5)

    @property
    def half(self) -> np.ndarray:
        return np.round((self.hi - self.lo) / 2, 5)


@dataclasses.dataclass(frozen=True)
class Layout:
    """A generated kitchen before ray casting: geometry, fixtures in slot order, objects, grid."""

    seed: int
    shape: str
    room_size: np.ndarray  # float64 [2]
    fixtures: tuple[FixtureSpec, ...]  # slot order, named
    structure: tuple[Box, ...]  # non-entity static geometry
    object_types: tuple[str, ...]  # slot order (sorted by type name)
    object_names: tuple[str, ...]
    microwave_wall: bool
    grid: navigation.NavGrid
    interaction: np.ndarray  # int32 [n_fixtures] free-cell index per fixture


@dataclasses.dataclass(frozen=True)
class Frame:
    """A run's local frame: world xy = origin + a * u + d * f (a along the run, d to the front)."""

    origin: tuple[float, float]
    u: tuple[int, int]
    f: tuple[int, int]

    @property
    def yaw(self) -> float:
        return math.atan2(self.f[1], self.f[0])

    def xy(self, a: float, d: float) -> tuple[float, float]:
        return (
            self.origin[0] + a * self.u[0] + d * self.f[0],
            self.origin[1] + a * self.u[1] + d * self.f[1],
        )

    def box(self, name: str, a0: float, a1: float, d0: float, d1: float, z0: float, z1: float,
            material: str = "carcass") -> Box:  # fmt: skip
        p, q = self.xy(a0, d0), self.xy(a1, d1)
        lo = (round(min(p[0], q[0]), 4), round(min(p[1], q[1]), 4), round(z0, 4))
        hi = (round(max(p[0], q[0]), 4), round(max(p[1], q[1]), 4), round(z1, 4))
        return Box(name, lo, hi, material)

    def point(self, a: float, d: float, z: float) -> tuple[float, float, float]:
        x, y = self.xy(a, d)
        return (round(x, 4), round(y, 4), round(z, 4))


@dataclasses.dataclass
class Module:
    """One 0.6 m module of a run. kind: F fridge, S sink, H stove, K counter, A appliance."""

    kind: str
    stretch: int = -1  # CounterTop index of a K module
    appliance: str = ""  # A modules: "MW" microwave, "CT" coffee + toaster, "C", "T"
    low_cab: int = 0  # spots of a low cabinet under it (0 = none)
    drawer: int = 0  # spots of a drawer under its worktop (0 = none)
    wall: str = ""  # "" / "cab" (wall cabinet) / "mw" (wall microwave) above it
    wall_spots: int = 0


@dataclasses.dataclass
class Run:
    """A straight counter run: along a wall between lo and hi (wall coordinate), or an island."""

    frame: Frame
    lo: float
    hi: float
    corner_lo: bool
    corner_hi: bool
    island: bool = False
    modules: list[Module] = dataclasses.field(default_factory=list)
    start: float = 0.0  # wall coordinate of the first module

    @property
    def capacity(self) -> int:
        return int(math.floor((self.hi - self.lo) / MODULE + 1e-9))

    @property
    def free_ends(self) -> tuple[str, ...]:
        if self.island:
            return ()
        return tuple(e for e, c in (("lo", self.corner_lo), ("hi", self.corner_hi)) if not c)


# --------------------------------------------------------------------------- runs per shape

S, E, N, W = 0, 1, 2, 3
_START_NB = {S: W, E: S, N: W, W: S}  # wall meeting each wall's t = 0 end
_END_NB = {S: E, E: N, N: E, W: N}  # wall meeting each wall's t = length end


def _wall_frame(wall: int, sx: float, sy: float) -> Frame:
    return {
        S: Frame((0.0, 0.0), (1, 0), (0, 1)),
        E: Frame((sx, 0.0), (0, 1), (-1, 0)),
        N: Frame((0.0, sy), (1, 0), (0, -1)),
        W: Frame((0.0, 0.0), (0, 1), (1, 0)),
    }[wall]


def _wall_length(wall: int, sx: float, sy: float) -> float:
    return sx if wall in (S, N) else sy


def _shape_walls(shape: str, sx: float, sy: float, rng: np.random.Generator) -> list[int]:
    if shape == "galley":
        return [S, N] if rng.integers(2) == 0 else [W, E]
    if shape == "L":
        return [(S, W), (S, E), (N, E), (N, W)][int(rng.integers(4))]
    if shape == "U":
        m = int(rng.integers(4))
        return [(m - 1) % 4, m, (m + 1) % 4]
    longer = (S, N) if sx >= sy else (W, E)
    return [longer[int(rng.integers(2))]]


def _wall_runs(walls: list[int], sx: float, sy: float) -> tuple[list[Run], list[Box]]:
    runs, corners = [], []
    for w in walls:
        length = _wall_length(w, sx, sy)
        c_lo, c_hi = _START_NB[w] in walls, _END_NB[w] in walls
        lo = DEPTH if c_lo else 0.0
        hi = length - (DEPTH if c_hi else 0.0)
        runs.append(Run(_wall_frame(w, sx, sy), lo, hi, c_lo, c_hi))
    done = set()
    for w in walls:
        for nb, at_end in ((_START_NB[w], False), (_END_NB[w], True)):
            key = frozenset((w, nb))
            if nb not in walls or key in done:
                continue
            done.add(key)
            fr = _wall_frame(w, sx, sy)
            length = _wall_length(w, sx, sy)
            a0 = length - DEPTH if at_end else 0.0
            corners.append(fr.box("corner", a0, a0 + DEPTH, 0, CARCASS_FRONT, 0, WORKTOP_BOTTOM))
            corners.append(fr.box("corner_top", a0, a0 + DEPTH, 0, DEPTH, WORKTOP_BOTTOM,
                                  WORKTOP_Z, "worktop"))  # fmt: skip
    return runs, corners


def _island_run(wall: int, sx: float, sy: float, rng: np.random.Generator) -> Run | None:
    length = _wall_length(wall, sx, sy)
    across = sy if wall in (S, N) else sx
    n_max = min(4, int(math.floor((length - 2 * ISLAND_END_GAP) / MODULE + 1e-9)))
    if n_max < 2:
        return None
    n = int(rng.integers(2, n_max + 1))
    slack = length - 2 * ISLAND_END_GAP - n * MODULE
    t0 = ISLAND_END_GAP + 0.05 * round(rng.uniform(0, slack) / 0.05)
    p0 = DEPTH + 0.05 * round(rng.uniform(*ISLAND_AISLE) / 0.05)
    if across - (p0 + DEPTH) < ISLAND_END_GAP:
        return None
    wf = _wall_frame(wall, sx, sy)
    toward_wall = bool(rng.integers(2))
    p = p0 + DEPTH if toward_wall else p0
    origin = (round(wf.origin[0] + p * wf.f[0], 4), round(wf.origin[1] + p * wf.f[1], 4))
    f = (-wf.f[0], -wf.f[1]) if toward_wall else wf.f
    run = Run(Frame(origin, wf.u, f), t0, t0 + n * MODULE, True, True, island=True)
    run.start = t0
    return run


# --------------------------------------------------------------------------- module rendering


class _Builder:
    """Collects fixtures and structure boxes while rendering runs."""

    def __init__(self) -> None:
        self.fixtures: list[FixtureSpec] = []
        self.structure: list[Box] = []
        self.stretch_parts: dict[int, list[tuple[Frame, float, float]]] = {}

    def static(self, fr: Frame, a0: float, a1: float, d0: float, d1: float, z0: float, z1: float,
               material: str = "carcass") -> None:  # fmt: skip
        self.structure.append(fr.box("s", a0, a1, d0, d1, z0, z1, material))

    def fixture(self, type_: str, fr: Frame, parts: list[tuple], spots: list[tuple],
                wall_mounted: bool = False) -> None:  # fmt: skip
        boxes = [fr.box(p[0], *p[1:]) for p in parts]
        pts = [fr.point(*s) for s in spots]
        self.fixtures.append(FixtureSpec(type_, fr.yaw, wall_mounted, boxes, pts))


def _lateral(n: int, span: float) -> list[float]:
    """n evenly spread offsets in [-span, span] (0 for n = 1)."""
    return [0.0] if n == 1 else [float(v) for v in np.round(np.linspace(-span, span, n), 4)]


def _render_low_cabinet(b: _Builder, fr: Frame, a0: float, n_spots: int) -> None:
    a1, z0, z1, fd = a0 + MODULE, PLINTH_Z, DRAWER_Z, CARCASS_FRONT
    parts = [
        ("back", a0, a1, 0, 0.02, z0, z1),
        ("left", a0, a0 + 0.02, 0.02, fd, z0, z1),
        ("right", a1 - 0.02, a1, 0.02, fd, z0, z1),
        ("bottom", a0 + 0.02, a1 - 0.02, 0.02, fd, z0, z0 + 0.03),
        ("shelf", a0 + 0.02, a1 - 0.02, 0.02, fd - 0.02, 0.37, 0.40),
        ("top", a0 + 0.02, a1 - 0.02, 0.02, fd, z1 - 0.03, z1),
    ]
    per_level = [(n_spots + 1) // 2, n_spots // 2]
    spots = [
        (a0 + 0.3 + off, 0.46, z)
        for z, k in zip(LOW_CAB_SPOT_Z, per_level, strict=True)
        for off in _lateral(k, 0.14)
        if k
    ]
    b.fixture("Cabinet", fr, parts, spots)


def _render_drawer(b: _Builder, fr: Frame, a0: float, n_spots: int) -> None:
    a1, z0, z1 = a0 + MODULE, DRAWER_Z, WORKTOP_BOTTOM - 0.01
    parts = [
        ("bottom", a0 + 0.01, a1 - 0.01, 0.02, CARCASS_FRONT, z0, z0 + 0.02),
        ("front", a0 + 0.01, a1 - 0.01, CARCASS_FRONT - 0.02, CARCASS_FRONT, z0 + 0.02, z1),
        ("back", a0 + 0.01, a1 - 0.01, 0.02, 0.04, z0 + 0.02, z1),
        ("left", a0 + 0.01, a0 + 0.03, 0.04, CARCASS_FRONT - 0.02, z0 + 0.02, z1),
        ("right", a1 - 0.03, a1 - 0.01, 0.04, CARCASS_FRONT - 0.02, z0 + 0.02, z1),
    ]
    spots = [(a0 + 0.3 + off, 0.3, DRAWER_SPOT_Z) for off in _lateral(n_spots, 0.17)]
    b.fixture("Drawer", fr, parts, spots)


def _render_base(b: _Builder, fr: Frame, a0: float, m: Module) -> None:
    """Plinth, lower zone (cabinet or carcass) and drawer zone of a base unit."""
    a1 = a0 + MODULE
    b.static(fr, a0, a1, 0, CARCASS_FRONT - 0.06, 0, PLINTH_Z)
    if m.low_cab:
        _render_low_cabinet(b, fr, a0, m.low_cab)
    else:
        b.static(fr, a0, a1, 0, CARCASS_FRONT, PLINTH_Z, DRAWER_Z)
    if m.kind == "S":
        b.static(fr, a0, a1, CARCASS_FRONT - 0.02, CARCASS_FRONT, DRAWER_Z, 0.76)
    elif m.drawer:
        _render_drawer(b, fr, a0, m.drawer)
    else:
        b.static(fr, a0, a1, 0, CARCASS_FRONT, DRAWER_Z, WORKTOP_BOTTOM)


def _render_fridge(b: _Builder, fr: Frame, a0: float) -> None:
    a1, top = a0 + MODULE, FRIDGE_HEIGHT - 0.04
    parts = [
        ("base", a0, a1, 0, DEPTH, 0, FRIDGE_SPOT_Z[0] - 0.02),
        ("back", a0, a1, 0, 0.03, FRIDGE_SPOT_Z[0] - 0.02, top),
        ("left", a0, a0 + 0.03, 0.03, DEPTH, FRIDGE_SPOT_Z[0] - 0.02, top),
        ("right", a1 - 0.03, a1, 0.03, DEPTH, FRIDGE_SPOT_Z[0] - 0.02, top),
        *[
            (f"shelf_{k}", a0 + 0.03, a1 - 0.03, 0.03, DEPTH - 0.02, z - 0.04, z - 0.02)
            for k, z in enumerate(FRIDGE_SPOT_Z[1:])
        ],
        ("top", a0, a1, 0, DEPTH, top, FRIDGE_HEIGHT),
    ]
    spots = [(a0 + 0.3 + off, 0.36, z) for z in FRIDGE_SPOT_Z for off in (-0.13, 0.13)]
    b.fixture("Fridge", fr, parts, spots)


def _render_sink(b: _Builder, fr: Frame, a0: float) -> None:
    a1, zt, zb, zw = a0 + MODULE, WORKTOP_Z, WORKTOP_BOTTOM, 0.76
    ba0, ba1, bd0, bd1 = a0 + 0.1, a1 - 0.1, 0.12, 0.50  # basin opening
    parts = [
        ("rim_back", a0, a1, 0, bd0, zb, zt),
        ("rim_front", a0, a1, bd1, DEPTH, zb, zt),
        ("rim_left", a0, ba0, bd0, bd1, zb, zt),
        ("rim_right", ba1, a1, bd0, bd1, zb, zt),
        ("basin", ba0, ba1, bd0, bd1, zw, zw + 0.02),
        ("basin_back", ba0, ba1, bd0, bd0 + 0.01, zw + 0.02, zb),
        ("basin_front", ba0, ba1, bd1 - 0.01, bd1, zw + 0.02, zb),
        ("basin_left", ba0, ba0 + 0.01, bd0 + 0.01, bd1 - 0.01, zw + 0.02, zb),
        ("basin_right", ba1 - 0.01, ba1, bd0 + 0.01, bd1 - 0.01, zw + 0.02, zb),
    ]
    spots = [(a0 + 0.3 + off, 0.31, SINK_SPOT_Z) for off in (-0.09, 0.09)]
    b.fixture("Sink", fr, parts, spots)


_BURNERS = {
    2: ((0.16, 0.30), (0.44, 0.30)),
    3: ((0.16, 0.18), (0.44, 0.18), (0.30, 0.44)),
    4: ((0.16, 0.18), (0.44, 0.18), (0.16, 0.44), (0.44, 0.44)),
}


def _render_stove(b: _Builder, fr: Frame, a0: float, n_burners: int) -> None:
    a1 = a0 + MODULE
    b.static(fr, a0, a1, 0, CARCASS_FRONT - 0.06, 0, PLINTH_Z)
    b.static(fr, a0, a1, 0, CARCASS_FRONT, PLINTH_Z, WORKTOP_BOTTOM)  # oven
    b.static(fr, a0, a1, 0, DEPTH, WORKTOP_BOTTOM, WORKTOP_Z, "worktop")  # hob
    for a, d in _BURNERS[n_burners]:
        r = 0.09
        part = ("burner", a0 + a - r, a0 + a + r, d - r, d + r, WORKTOP_Z, WORKTOP_Z + 0.02)
        b.fixture("StoveBurner", fr, [part], [(a0 + a, d, BURNER_SPOT_Z)])


def _render_microwave(b: _Builder, fr: Frame, ac: float, z0: float, d0: float,
                      wall: bool) -> None:  # fmt: skip
    a0, a1, d1, z1 = ac - 0.25, ac + 0.25, d0 + 0.38, z0 + 0.30
    parts = [
        ("floor", a0, a1, d0, d1, z0, z0 + MICROWAVE_FLOOR - 0.01),
        ("top", a0, a1, d0, d1, z1 - 0.02, z1),
        ("back", a0, a1, d0, d0 + 0.02, z0 + MICROWAVE_FLOOR - 0.01, z1 - 0.02),
        ("left", a0, a0 + 0.02, d0 + 0.02, d1, z0 + MICROWAVE_FLOOR - 0.01, z1 - 0.02),
        ("panel", a1 - 0.14, a1, d0 + 0.02, d1, z0 + MICROWAVE_FLOOR - 0.01, z1 - 0.02),
    ]
    spot = (ac - 0.06, d0 + 0.2, round(z0 + MICROWAVE_FLOOR, 4))
    b.fixture("Microwave", fr, parts, [spot], wall_mounted=wall)


def _render_coffee(b: _Builder, fr: Frame, ac: float) -> None:
    a0, a1, z = ac - 0.13, ac + 0.13, WORKTOP_Z
    parts = [
        ("tray", a0, a1, 0.04, 0.36, z, z + 0.03),
        ("column", a0, a1, 0.04, 0.16, z + 0.03, z + 0.36),
        ("head", a0, a1, 0.16, 0.36, z + 0.24, z + 0.36),
    ]
    b.fixture("CoffeeMachine", fr, parts, [(ac, 0.27, COFFEE_SPOT_Z)])


def _render_toaster(b: _Builder, fr: Frame, ac: float) -> None:
    a0, a1, d0, d1, z = ac - 0.13, ac + 0.13, 0.12, 0.30, WORKTOP_Z
    parts = [
        ("base", a0, a1, d0, d1, z, z + 0.05),
        ("left", a0, a0 + 0.03, d0, d1, z + 0.05, z + 0.2),
        ("right", a1 - 0.03, a1, d0, d1, z + 0.05, z + 0.2),
        ("back", a0 + 0.03, a1 - 0.03, d0, d0 + 0.03, z + 0.05, z + 0.2),
        ("front", a0 + 0.03, a1 - 0.03, d1 - 0.03, d1, z + 0.05, z + 0.2),
    ]
    b.fixture("Toaster", fr, parts, [(ac, 0.21, TOASTER_SPOT_Z)])


def _render_wall_cabinet(b: _Builder, fr: Frame, a0: float, zc: float, n_spots: int) -> None:
    a1, z0, z1, dd = a0 + MODULE, zc - WALL_CAB_HALF_Z, zc + WALL_CAB_HALF_Z, WALL_CAB_DEPTH
    parts = [
        ("back", a0, a1, 0, 0.02, z0, z1),
        ("left", a0, a0 + 0.02, 0.02, dd, z0, z1),
        ("right", a1 - 0.02, a1, 0.02, dd, z0, z1),
        ("bottom", a0 + 0.02, a1 - 0.02, 0.02, dd, z0, z0 + 0.02),
        ("shelf", a0 + 0.02, a1 - 0.02, 0.02, dd - 0.02, zc - 0.09, zc - 0.07),
        ("top", a0 + 0.02, a1 - 0.02, 0.02, dd, z1 - 0.02, z1),
    ]
    spots = [(a0 + 0.3 + off, 0.2, round(zc - 0.05, 4)) for off in _lateral(n_spots, 0.2)]
    b.fixture("Cabinet", fr, parts, spots, wall_mounted=True)


def _render_run(b: _Builder, run: Run, n_burners: int, wall_cab_z: float, mw_spot_z: float
                ) -> None:  # fmt: skip
    fr = run.frame
    for k, m in enumerate(run.modules):
        a0 = run.start + k * MODULE
        ac = a0 + MODULE / 2
        if m.kind == "F":
            _render_fridge(b, fr, a0)
        elif m.kind == "H":
            _render_stove(b, fr, a0, n_burners)
        else:
            _render_base(b, fr, a0, m)
            if m.kind == "S":
                _render_sink(b, fr, a0)
            elif m.kind == "K":
                b.stretch_parts.setdefault(m.stretch, []).append((fr, a0, a0 + MODULE))
            else:
                b.static(fr, a0, a0 + MODULE, 0, DEPTH, WORKTOP_BOTTOM, WORKTOP_Z, "worktop")
                if m.appliance == "MW":
                    _render_microwave(b, fr, ac, WORKTOP_Z, 0.02, wall=False)
                elif m.appliance == "CT":
                    _render_coffee(b, fr, a0 + 0.16)
                    _render_toaster(b, fr, a0 + 0.45)
                elif m.appliance == "C":
                    _render_coffee(b, fr, ac)
                else:
                    _render_toaster(b, fr, ac)
        if m.wall == "cab":
            _render_wall_cabinet(b, fr, a0, wall_cab_z, m.wall_spots)
        elif m.wall == "mw":
            _render_microwave(b, fr, ac, round(mw_spot_z - MICROWAVE_FLOOR, 4), 0.0, wall=True)
    end = run.start + len(run.modules) * MODULE
    if not run.island and run.corner_lo and run.corner_hi and run.hi - end > 1e-6:
        b.static(fr, end, run.hi, 0, CARCASS_FRONT, 0, WORKTOP_BOTTOM)  # filler up to corner
        b.static(fr, end, run.hi, 0, DEPTH, WORKTOP_BOTTOM, WORKTOP_Z, "worktop")


def _render_countertops(b: _Builder) -> None:
    for sid in sorted(b.stretch_parts):
        pieces = b.stretch_parts[sid]
        fr = pieces[0][0]
        a0, a1 = min(p[1] for p in pieces), max(p[2] for p in pieces)
        n = int(round((a1 - a0) / COUNTER_SPOT_STEP))
        spots = [(a0 + COUNTER_SPOT_STEP * (k + 0.5), 0.35, COUNTER_SPOT_Z) for k in range(n)]
        parts = [("top", a0, a1, 0, DEPTH, WORKTOP_BOTTOM, WORKTOP_Z)]
        b.fixture("CounterTop", fr, parts, spots)


def _render_table(rng: np.random.Generator, centre: tuple[float, float], size: tuple[float, float],
                  yaw: float) -> FixtureSpec:  # fmt: skip
    cx, cy = centre
    hx, hy = size[0] / 2, size[1] / 2
    fr = Frame((0.0, 0.0), (1, 0), (0, 1))
    parts = [("top", cx - hx, cx + hx, cy - hy, cy + hy, TABLE_TOP_Z - 0.03, TABLE_TOP_Z)]
    for k, (sx_, sy_) in enumerate(((-1, -1), (1, -1), (-1, 1), (1, 1))):
        lx, ly = cx + sx_ * (hx - 0.06), cy + sy_ * (hy - 0.06)
        parts.append((f"leg_{k}", lx - 0.025, lx + 0.025, ly - 0.025, ly + 0.025, 0,
                      TABLE_TOP_Z - 0.03))  # fmt: skip
    n = int(rng.integers(4, cat.MAX_SPOTS + 1))
    long_x = size[0] >= size[1]
    cols = (n + 1) // 2
    along, across = (hx, hy) if long_x else (hy, hx)
    spots = []
    for row, count in enumerate((cols, n - cols)):
        for c in range(count):
            p = -along + 2 * along * (c + 0.5) / cols
            q = across / 2 * (1 if row == 0 else -1)
            dx, dy = (p, q) if long_x else (q, p)
            spots.append((cx + dx, cy + dy, TABLE_SPOT_Z))
    boxes = [fr.box(p[0], *p[1:]) for p in parts]
    pts = [fr.point(*s) for s in spots]
    return FixtureSpec("DiningTable", yaw, False, boxes, pts)


# --------------------------------------------------------------------------- planning


def _floor_footprints(boxes: list[Box]) -> np.ndarray:
    rows = [(b.lo[0], b.lo[1], b.hi[0], b.hi[1]) for b in boxes
            if b.lo[2] < navigation.WALL_MOUNT_MIN_Z - 1e-6]  # fmt: skip
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


def _all_boxes(b: _Builder, extra: list[FixtureSpec] = ()) -> list[Box]:
    return [*b.structure, *(x for f in (*b.fixtures, *extra) for x in f.boxes)]


def _interaction_cells(fixtures: list[FixtureSpec], grid: navigation.NavGrid) -> np.ndarray:
    return np.array(
        [navigation.interaction_cell(grid.cell_xy, f.center[:2], f.half[:2], f.yaw)
         for f in fixtures],
        dtype=np.int32,
    )  # fmt: skip


def _rect_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance between rectangle a (4,) and rectangles b (k, 4), 0 when overlapping."""
    dx = np.maximum(np.maximum(b[:, 0] - a[2], a[0] - b[:, 2]), 0.0)
    dy = np.maximum(np.maximum(b[:, 1] - a[3], a[1] - b[:, 3]), 0.0)
    return np.hypot(dx, dy)


def _place_table(rng: np.random.Generator, room: np.ndarray, b: _Builder,
                 grid0: navigation.NavGrid) -> FixtureSpec | None:  # fmt: skip
    """A dining table in open floor that cuts nothing off, or None where none fits."""
    size = TABLE_SIZES[int(rng.integers(len(TABLE_SIZES)))]
    if rng.integers(2):
        size = (size[1], size[0])
    hx, hy = size[0] / 2, size[1] / 2
    fp = _floor_footprints(_all_boxes(b))
    xs = np.round(np.arange(TABLE_WALL_GAP + hx, room[0] - TABLE_WALL_GAP - hx + 1e-9, 0.05), 4)
    ys = np.round(np.arange(TABLE_WALL_GAP + hy, room[1] - TABLE_WALL_GAP - hy + 1e-9, 0.05), 4)
    cands = [(float(x), float(y)) for x in xs for y in ys]
    if not cands:
        return None
    tried = 0
    for idx in rng.permutation(len(cands)):
        cx, cy = cands[int(idx)]
        rect = np.array([cx - hx, cy - hy, cx + hx, cy + hy])
        if len(fp) and _rect_gap(rect, fp).min() < TABLE_CLEARANCE:
            continue
        tried += 1
        if tried > 25:
            return None
        grid1 = navigation.make_grid(room, np.vstack([fp, rect[None]]))
        under = navigation.occupancy(room, rect[None])
        lost = ~grid0.blocked & grid1.blocked & ~under
        if lost.any():
            continue
        # Face the side with the most open floor.
        best, yaw = -1.0, 0.0
        for cand_yaw in (0.0, math.pi / 2, math.pi, -math.pi / 2):
            fwd = np.round([math.cos(cand_yaw), math.sin(cand_yaw)], 6)
            reach = abs(fwd[0]) * hx + abs(fwd[1]) * hy + 0.4
            q = np.array([cx, cy]) + fwd * reach
            qr = np.array([q[0], q[1], q[0], q[1]])
            walls = min(q[0], room[0] - q[0], q[1], room[1] - q[1])
            clear = min(walls, float(_rect_gap(qr, fp).min()) if len(fp) else walls)
            if clear > best + 1e-9:
                best, yaw = clear, cand_yaw
        return _render_table(rng, (cx, cy), size, yaw)
    return None


def _arrange(rng: np.random.Generator, blocks: list[list[Module]], fridge_end: str
             ) -> list[Module]:  # fmt: skip
    """Order a run's blocks: the fridge at its free end, CounterTops apart where possible."""
    fridge = [bl for bl in blocks if bl[0].kind == "F"]
    rest = [bl for bl in blocks if bl[0].kind != "F"]
    order = rest
    for _ in range(10):
        order = [rest[int(i)] for i in rng.permutation(len(rest))]
        kinds = [bl[0].kind for bl in order]
        if not any(a == "K" and c == "K" for a, c in zip(kinds, kinds[1:], strict=False)):
            break
    seq = (fridge + order) if fridge_end == "lo" else (order + fridge)
    return [m for bl in seq for m in bl]


def _attempt(rng: np.random.Generator, seed: int, shape: str) -> Layout | None:
    sx = round(0.05 * int(rng.integers(round(ROOM_MIN / 0.05), round(ROOM_MAX / 0.05) + 1)), 2)
    sy = round(0.05 * int(rng.integers(round(ROOM_MIN / 0.05), round(ROOM_MAX / 0.05) + 1)), 2)
    room = np.array([sx, sy], dtype=np.float64)
    walls = _shape_walls(shape, sx, sy, rng)
    runs, corner_boxes = _wall_runs(walls, sx, sy)
    island = _island_run(walls[0], sx, sy, rng) if shape == "island" else None
    if shape == "island" and island is None:
        return None

    mw_wall = bool(rng.random() < 0.5)
    n_burners = int(rng.integers(2, 5))
    split_ct = bool(rng.random() < 0.4)
    lengths = [int(v) for v in rng.integers(2, 5, size=int(rng.integers(2, 4)))]
    n_low = int(rng.integers(2, 5))
    n_high = min(int(rng.integers(2, 5)), 7 - n_low)
    n_drawers = int(rng.integers(1, 3))
    want_table = bool(rng.random() < 0.7)
    wall_cab_z = round(float(rng.uniform(*WALL_CAB_CENTRE_Z)), 2)
    mw_spot_z = round(float(rng.uniform(*MICROWAVE_WALL_SPOT_Z)), 2)

    # Blocks of modules; the island takes the first CounterTop (and maybe the sink or stove).
    apps = ([] if mw_wall else ["MW"]) + (["C", "T"] if split_ct else ["CT"])
    blocks: list[list[Module]] = [[Module("S")], [Module("H")], *[[Module("A", appliance=a)]
                                                                   for a in apps]]  # fmt: skip
    stretches = [[Module("K", stretch=i) for _ in range(n)] for i, n in enumerate(lengths)]
    if island is not None:
        extra = ("", "S", "H")[int(rng.integers(3))]
        n_k = island.capacity - (1 if extra else 0)
        if n_k < 2:
            n_k, extra = island.capacity, ""
        mods = [Module("K", stretch=0) for _ in range(n_k)]
        if extra:
            blocks = [bl for bl in blocks if bl[0].kind != extra]
            mods = [Module(extra), *mods] if rng.integers(2) else [*mods, Module(extra)]
        island.modules = mods
        island.hi = island.lo + len(mods) * MODULE
        stretches = stretches[1:]

    # Fridge onto a run with a free end, then the single modules, then the CounterTop stretches
    # (shortened, or the third dropped, where they do not fit).
    placed: list[list[list[Module]]] = [[] for _ in runs]
    room_left = [r.capacity for r in runs]
    with_end = [i for i, r in enumerate(runs) if r.free_ends]
    if not with_end:
        return None
    fr_run = with_end[int(rng.integers(len(with_end)))]
    placed[fr_run].append([Module("F")])
    room_left[fr_run] -= 1
    for bl in blocks + stretches:
        while True:
            ok = [i for i, c in enumerate(room_left) if c >= len(bl)]
            if ok:
                i = ok[int(rng.integers(len(ok)))]
                placed[i].append(bl)
                room_left[i] -= len(bl)
                break
            if bl[0].kind == "K" and len(bl) > 2:
                bl.pop()
                continue
            if bl[0].kind == "K":
                break  # drop this CounterTop; the count is checked below
            return None
    for i, run in enumerate(runs):
        if i == fr_run:
            ends = run.free_ends
            fridge_end = ends[int(rng.integers(len(ends)))]
        else:
            fridge_end = "hi" if run.corner_lo else "lo"
        run.modules = _arrange(rng, placed[i], fridge_end)
        width = len(run.modules) * MODULE
        if run.corner_lo:
            run.start = run.lo
        elif run.corner_hi:
            run.start = run.hi - width
        else:
            run.start = run.lo + 0.05 * round(float(rng.uniform(0, run.hi - run.lo - width)) / 0.05)
        run.start = round(run.start, 4)
    all_runs = runs + ([island] if island is not None else [])
    mods = [m for r in all_runs for m in r.modules]
    n_stretch = len({m.stretch for m in mods if m.kind == "K"})
    if not 2 <= n_stretch <= 3:
        return None

    # Under-counter cabinets and drawers, wall cabinets and the wall microwave.
    low_ok = [m for m in mods if m.kind in "KAS"]
    drawer_ok = [m for m in mods if m.kind in "KA"]
    if len(low_ok) < n_low or len(drawer_ok) < n_drawers:
        return None
    for i in rng.choice(len(low_ok), n_low, replace=False):
        low_ok[int(i)].low_cab = int(rng.integers(2, 5))
    for i in rng.choice(len(drawer_ok), n_drawers, replace=False):
        drawer_ok[int(i)].drawer = int(rng.integers(2, 4))
    wall_mods = [m for r in runs for m in r.modules]
    if mw_wall:
        mw_ok = [m for m in wall_mods if m.kind in "KH"]
        if not mw_ok:
            return None
        mw_ok[int(rng.integers(len(mw_ok)))].wall = "mw"
    cab_ok = [m for m in wall_mods if m.kind in "KAS" and not m.wall]
    n_high = min(n_high, len(cab_ok))
    if n_high < 2:
        return None
    for i in rng.choice(len(cab_ok), n_high, replace=False):
        cab_ok[int(i)].wall = "cab"
        cab_ok[int(i)].wall_spots = int(rng.integers(2, 5))

    b = _Builder()
    b.structure.extend(corner_boxes)
    for run in all_runs:
        _render_run(b, run, n_burners, wall_cab_z, mw_spot_z)
    _render_countertops(b)

    grid = navigation.make_grid(room, _floor_footprints(_all_boxes(b)))
    if (_interaction_cells(b.fixtures, grid) < 0).any():
        return None
    table = _place_table(rng, room, b, grid) if want_table else None
    fixtures = b.fixtures + ([table] if table is not None else [])
    put_spots = sum(len(f.spots) for f in fixtures if f.type in ("CounterTop", "DiningTable"))
    if put_spots < MIN_PUT_SPOTS or len(fixtures) > MAX_FIXTURES_USED:
        return None

    # Canonical slot order and names, then the final grid and interaction cells.
    fixtures.sort(key=lambda f: (f.type, *(round(float(v), 3) for v in f.center)))
    counts: dict[str, int] = {}
    for f in fixtures:
        f.name = f"{f.type}_{counts.get(f.type, 0)}"
        counts[f.type] = counts.get(f.type, 0) + 1
    grid = navigation.make_grid(room, _floor_footprints(_all_boxes(b, [table] if table else [])))
    inter = _interaction_cells(fixtures, grid)
    if (inter < 0).any():
        return None

    n_extra = int(rng.integers(0, MAX_EXTRA_OBJECTS + 1))
    extras = [str(x) for x in rng.choice(EXTRA_OBJECT_POOL, n_extra, replace=False)]
    obj_types = tuple(sorted([*cat.OBJECT_TYPES, *extras]))
    obj_names = tuple(f"{t}_{obj_types[:k].count(t)}" for k, t in enumerate(obj_types))
    return Layout(
        seed=seed, shape=shape, room_size=room, fixtures=tuple(fixtures),
        structure=tuple(b.structure), object_types=obj_types, object_names=obj_names,
        microwave_wall=mw_wall, grid=grid, interaction=inter,
    )  # fmt: skip


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"kitchen seed must be an int >= 0 (pinned: 0-29), got {seed!r}")
    return int(seed)


def generate_layout(seed: int) -> Layout:
    """The kitchen layout of a seed (deterministic; redraws until every rule holds)."""
    seed = _check_seed(seed)
    rng = np.random.default_rng(seed)
    shape = SHAPES[int(rng.integers(len(SHAPES)))]
    for _ in range(MAX_ATTEMPTS):
        layout = _attempt(rng, seed, shape)
        if layout is not None:
            return layout
    raise RuntimeError(f"no valid kitchen layout for seed {seed} in {MAX_ATTEMPTS} attempts")


# --------------------------------------------------------------------------- the Kitchen record


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr = np.ascontiguousarray(arr)
    arr.flags.writeable = False
    return arr


def build_kitchen(seed: int) -> Kitchen:
    """Generate, build the MJCF, ray-cast line of sight and pack the `Kitchen` of a seed."""
    layout = generate_layout(seed)
    xml = mjcf_builder.build_xml(layout)
    nf, mf = len(layout.fixtures), cat.MAX_FIXTURES

    entity_type = np.zeros(cat.N_SLOTS, dtype=np.int32)
    names = [""] * cat.N_SLOTS
    for s, f in enumerate(layout.fixtures):
        entity_type[s], names[s] = cat.type_id(f.type), f.name
    for k, (t, name) in enumerate(zip(layout.object_types, layout.object_names, strict=True)):
        entity_type[mf + k], names[mf + k] = cat.type_id(t), name

    fixture_pos = np.zeros((mf, 3), dtype=np.float32)
    fixture_half = np.zeros((mf, 3), dtype=np.float32)
    fixture_yaw = np.zeros(mf, dtype=np.float32)
    wall_mounted = np.zeros(mf, dtype=bool)
    interaction = np.full(mf, -1, dtype=np.int32)
    spot_pos = np.zeros((mf, cat.MAX_SPOTS, 3), dtype=np.float32)
    n_spots = np.zeros(mf, dtype=np.int32)
    spot_loc = np.full((mf, cat.MAX_SPOTS), -1, dtype=np.int32)
    loc_pos = [fixture_pos[s] for s in range(mf)]
    for s, f in enumerate(layout.fixtures):
        fixture_pos[s], fixture_half[s] = f.center, f.half
        fixture_yaw[s], wall_mounted[s] = f.yaw, f.wall_mounted
        interaction[s] = layout.interaction[s]
        n_spots[s] = len(f.spots)
        loc_pos[s] = f.center
        for k, p in enumerate(f.spots):
            spot_pos[s, k] = p
            spot_loc[s, k] = len(loc_pos)
            loc_pos.append(np.asarray(p, dtype=np.float64))
    types = [f.type for f in layout.fixtures] + [""] * (mf - nf)
    target, alt, owner = visibility.location_targets(
        types, fixture_pos, fixture_half, fixture_yaw, spot_pos, n_spots
    )
    los_loc, los_cell = visibility.los_tables(
        xml, names[:nf], layout.grid.cell_xy, target, alt, owner
    )
    loc = np.array(loc_pos, dtype=np.float64)
    grid = layout.grid
    return Kitchen(
        seed=layout.seed,
        shape=layout.shape,
        room_size=_readonly(layout.room_size.astype(np.float32)),
        entity_type=_readonly(entity_type),
        entity_name=tuple(names),
        fixture_pos=_readonly(fixture_pos),
        fixture_half=_readonly(fixture_half),
        fixture_yaw=_readonly(fixture_yaw),
        wall_mounted=_readonly(wall_mounted),
        interaction_cell=_readonly(interaction),
        spot_pos=_readonly(spot_pos),
        n_spots=_readonly(n_spots),
        spot_loc=_readonly(spot_loc),
        grid_blocked=_readonly(grid.blocked.astype(bool)),
        cell_ij=_readonly(grid.cell_ij.astype(np.int32)),
        cell_xy=_readonly(grid.cell_xy.astype(np.float32)),
        cell_dist=_readonly(navigation.bfs_distances(grid)),
        loc_pos=_readonly(loc.astype(np.float32)),
        los_cell_loc=_readonly(los_loc),
        los_cell_cell=_readonly(los_cell),
        mjcf_xml=xml,
    )


# --------------------------------------------------------------------------- pinned digests


def pinned_digests() -> dict[str, str]:
    """The committed digests of kitchens 0-29 (keys are the seeds as strings)."""
    data = json.loads(PINNED_DIGESTS_PATH.read_text())
    return data["digests"]


def write_pinned_digests() -> dict[str, str]:
    """Rebuild kitchens 0-29 and write their digests (bump GENERATOR_VERSION first!)."""
    digests = {str(s): build_kitchen(s).digest() for s in range(N_PINNED)}
    payload = {
        "generator_version": GENERATOR_VERSION,
        "note": "sha256 Kitchen.digest() of kitchens 0-29; regenerating requires bumping "
        "GENERATOR_VERSION (python -m benchmark.kitchens.generator --write-digests)",
        "digests": digests,
    }
    PINNED_DIGESTS_PATH.write_text(json.dumps(payload, indent=1) + "\n")
    return digests


def _main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write-digests", action="store_true",
                        help="rebuild kitchens 0-29 and rewrite pinned_digests.json")  # fmt: skip
    parser.add_argument("--summary", type=int, nargs="*", metavar="SEED",
                        help="print a one-line summary of kitchens (default 0-29)")  # fmt: skip
    args = parser.parse_args()
    if args.write_digests:
        write_pinned_digests()
        print(f"wrote {PINNED_DIGESTS_PATH} (generator version {GENERATOR_VERSION})")
    if args.summary is not None:
        for s in args.summary or range(N_PINNED):
            t0 = time.perf_counter()
            k = build_kitchen(s)
            dt = time.perf_counter() - t0
            mw = "wall" if k.wall_mounted[k.slots_of_type("Microwave")[0]] else "counter"
            print(f"{s:3d} {k.shape:7s} room {k.room_size[0]:.2f}x{k.room_size[1]:.2f} "
                  f"cells {k.n_cells:3d} fixtures {k.n_fixtures:2d} objects {k.n_objects:2d} "
                  f"locs {k.n_locs:3d} microwave {mw:7s} {dt:.2f}s")  # fmt: skip


if __name__ == "__main__":
    _main()
