"""Physical kitchens as plain MuJoCo models plus the index arrays the planner and read-back use.

The physics backend builds a kitchen with dm_control (`benchmark.physics.arena.build_scene`). Here
the compiled model is saved as MuJoCo's binary `.mjb` with its indices (`.npz`) under
``$SMART_HELP_CACHE/mjx/<version>/``, so a machine without dm_control (a GPU box) loads the very
same model. The version is a hash of the scene's source files and the MuJoCo version: any change to
the scene invalidates the cache.

    model, index = load_scene(20)            # builds and exports on first use (needs dm_control)
    export_scenes(range(30), "scenes/")      # for carrying to another machine
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path

import mujoco
import numpy as np

from benchmark import catalogue as cat

F, N, S = cat.MAX_FIXTURES, cat.N_SLOTS, cat.MAX_SPOTS
SCENE_DIR_ENV = "SMART_HELP_MJX_SCENES"  # an explicit directory of exported scenes (optional)
_SOURCES = ("params.py", "entities.py", "arena.py")


@dataclasses.dataclass(frozen=True)
class SceneIndex:
    """Raw MuJoCo indices of a kitchen scene (numpy; see `benchmark.physics.arena.KitchenScene`)."""

    kitchen_id: int
    obj_slots: np.ndarray  # [n_obj] object slots present
    obj_qadr: np.ndarray  # [N] freejoint qpos address (-1 absent)
    obj_dadr: np.ndarray  # [N]
    obj_body: np.ndarray  # [N]
    obj_geom: np.ndarray  # [N]
    spot_site: np.ndarray  # [F, S] (-1 none)
    door_q: np.ndarray  # [F]
    door_d: np.ndarray  # [F]
    door_kind: np.ndarray  # [F] 0 none, 1 hinge, 2 drawer
    switch_q: np.ndarray  # [F]
    switch_d: np.ndarray  # [F]
    weld: np.ndarray  # [2, N] equality ids (-1 none)
    base_q: np.ndarray  # [2, 3]
    base_d: np.ndarray  # [2, 3]
    hand_q: np.ndarray  # [2, 3]
    hand_d: np.ndarray  # [2, 3]
    hand_act: np.ndarray  # [2, 3]
    hand_body: np.ndarray  # [2]
    lift_joint: np.ndarray  # [2]
    lock_eq: np.ndarray  # [n_mw, 2] microwave interlock equality ids (door lock, switch lock)
    lock_fixture: np.ndarray  # [n_mw] the microwave's fixture index

    def save(self, path: Path) -> None:
        np.savez(path, **{f.name: np.asarray(getattr(self, f.name)) for f in _FIELDS})

    @classmethod
    def load(cls, path: Path) -> SceneIndex:
        with np.load(path) as z:
            kw = {f.name: np.asarray(z[f.name]) for f in _FIELDS}
        kw["kitchen_id"] = int(kw["kitchen_id"])
        return cls(**kw)


_FIELDS = dataclasses.fields(SceneIndex)


def scene_version() -> str:
    """Hash of the physical scene's sources and the MuJoCo version (the cache key)."""
    h = hashlib.sha256(mujoco.__version__.encode())
    here = Path(__file__).resolve().parent.parent / "physics"
    for name in _SOURCES:
        path = here / name
        if path.exists():  # an installed copy without the physics sources uses what was exported
            h.update(path.read_bytes())
    return h.hexdigest()[:12]


def scene_dir() -> Path:
    explicit = os.environ.get(SCENE_DIR_ENV)
    if explicit:
        return Path(explicit).expanduser()
    from benchmark.kitchens import CACHE_ENV, DEFAULT_CACHE_ROOT

    root = Path(os.environ.get(CACHE_ENV) or DEFAULT_CACHE_ROOT).expanduser()
    return root / "mjx" / scene_version()


def index_of(scene) -> SceneIndex:
    """The indices of a `benchmark.physics.scene.KitchenScene`."""
    kw = {f.name: np.asarray(getattr(scene, f.name)) for f in _FIELDS if f.name != "kitchen_id"}
    return SceneIndex(kitchen_id=int(scene.kitchen.seed), **kw)


def _paths(directory: Path, kitchen_id: int) -> tuple[Path, Path]:
    return directory / f"kitchen_{kitchen_id}.mjb", directory / f"kitchen_{kitchen_id}.npz"


def export_scene(kitchen_id: int, directory: Path | str | None = None) -> Path:
    """Build a kitchen's physical scene (dm_control) and save model + indices; returns the .mjb."""
    from benchmark.kitchens import load_kitchen
    from benchmark.physics.arena import build_scene

    directory = Path(directory) if directory is not None else scene_dir()
    directory.mkdir(parents=True, exist_ok=True)
    scene = build_scene(load_kitchen(kitchen_id))
    mjb, npz = _paths(directory, kitchen_id)
    tmp = mjb.with_suffix(".tmp.mjb")
    mujoco.mj_saveModel(scene.model, str(tmp), None)
    index_of(scene).save(npz)
    tmp.replace(mjb)  # the .mjb last: its presence means the pair is complete
    return mjb


def export_scenes(kitchen_ids, directory: Path | str | None = None) -> list[Path]:
    return [export_scene(int(k), directory) for k in kitchen_ids]


def load_scene(kitchen_id: int) -> tuple[mujoco.MjModel, SceneIndex]:
    """A kitchen's model and indices from the scene cache, exported on first use."""
    mjb, npz = _paths(scene_dir(), int(kitchen_id))
    if not mjb.exists():
        try:
            export_scene(int(kitchen_id))
        except ImportError as e:  # no dm_control here: scenes must be exported elsewhere
            raise RuntimeError(
                f"kitchen {kitchen_id}: no exported MJX scene in {scene_dir()} and dm_control is "
                f"not installed to build one ({e}); export with `benchmark.mjx.scene.export_scenes`"
                f" on a machine that has it and set {SCENE_DIR_ENV}"
            ) from e
    return mujoco.MjModel.from_binary_path(str(mjb)), SceneIndex.load(npz)
