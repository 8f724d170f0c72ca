"""The opponent-model trajectory dataset (issue 5, part 1; SPEC 5, 6, 10; paper supp. "Trajectory dataset").

Generated on the world kernel in big batches: training episodes are sampled with
`sample_training_episode` (the paper's task mix and the 7 capability types), the main agent runs its
expert policy inside `env.step`, and the helper acts uniformly at random over its observation's
`action_mask`. `jit(vmap(lax.scan(...)))` rolls out a chunk of episodes (mixed kitchens) over the 30
steps in one compiled call and records, at every step, the helper's observation and the main agent's
labels.

Layout: one row per (episode, step) where the episode had not ended. Row i is both a frame and the
sample (window) that *ends* at that frame: window i = frames i-4..i of the same episode (steps
t-4..t); at the start of an episode the missing frames are padding, flagged by `frame_valid` and
zero-filled by `Dataset.batch`. Labels of row i are those of its last frame: the main agent's current
goal at step t (the goal under `world.pointer`, the one its next action pursues; `Wait` once the
pointer is past the last goal), with the goal kind replaced by `Unknown` when the main agent is
invisible to the helper in every valid frame of the window; the capability vector and type.

Selection: episode j (j = 0, 1, ...) uses kitchen `kitchens[j % K]` and an episode seed hashed from
(dataset seed, j); episodes are taken in order with all their rows until `n_windows` rows are
collected (the last episode may be cut). The content is therefore a pure function of
(n_windows, kitchens, seed): independent of the batch size, and a smaller dataset is a prefix of a
larger one with the same seed. See docs/dataset.md for the file format.

    python -m models.dataset build --out data/opponent_train.npz [--n 60024] [--split train|val]
    python -m models.dataset stats data/opponent_train.npz
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import io
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from benchmark import catalogue as cat
from benchmark import config
from benchmark.kitchens import TEST_KITCHENS, TRAIN_KITCHENS
from benchmark.kitchens.kitchen import GENERATOR_VERSION
from benchmark.world import types as T
from benchmark.world.env import SmartHelpEnv, reset, step
from benchmark.world.episodes import sample_training_episode

SCHEMA_VERSION = 1
FORMAT = "smart-help-opponent-dataset"
DEFAULT_N_WINDOWS = 60_024  # the paper's dataset size
DEFAULT_WINDOW = 5
N, G, STEPS = cat.N_SLOTS, config.MAX_GOALS, config.MAX_STEPS
MAIN, HELPER = 0, 1  # agent axis of the agent_* fields (the kernel's order)
_SEED_TAG = 0x5EED_0D5  # mixes into episode seeds so they differ from other samplers' seeds

# The paper's Table "Dataset Statistics" (their label names in brackets; it has no KeepOff column
# and its counts sum to 60,015, not 60,024).
PAPER_GOAL_COUNTS: dict[str, int] = {
    "Wait": 12953, "Get": 8295, "In": 3420, "On": 214, "KeepOpen": 5066, "KeepClose": 4192,
    "KeepOn": 2337, "KeepOff": 2384, "Unknown": 21154,
}  # fmt: skip
PAPER_LABEL_NAMES = {
    "KeepOpen": "Open",
    "KeepOn": "ToggleOn",
    "KeepOff": "ToggleOff",
    "Unknown": "None",
}

# Stored arrays: name -> (dtype, shape after the leading axis). Rows: frame/window fields (n rows);
# episode_* fields have one row per episode. Floats are float16 where the error is negligible
# (positions/distances < 4 mm in a <= 8 m room, yaw < 1e-3 rad, masses < 1e-3 relative).
ROW_FIELDS: dict[str, tuple[str, tuple[int, ...]]] = {
    "episode": ("int32", ()),  # index into the episode_* tables
    "step": ("uint8", ()),  # t: steps taken before this frame's observation
    # Helper observation: entity table in the kitchen's slot order (SPEC 6).
    "entity_type": ("uint8", (N,)),
    "present": ("bool", (N,)),
    "visible": ("bool", (N,)),
    "visible_to_main": ("bool", (N,)),
    "parent_type": ("uint8", (N,)),
    "parent_slot": ("int8", (N,)),  # -1 unknown / none
    "is_picked_up": ("bool", (N,)),
    "is_open": ("bool", (N,)),
    "is_cooked": ("bool", (N,)),
    "is_on": ("bool", (N,)),
    "mass": ("float16", (N,)),
    "position": ("float16", (N, 3)),  # height = position[..., 2]
    "distance": ("float16", (N,)),
    # Agent rows, axis 1: 0 = main (zeros while invisible), 1 = helper.
    "agent_visible": ("bool", (2,)),
    "agent_position": ("float16", (2, 3)),
    "agent_yaw": ("float16", (2,)),
    "agent_held_type": ("uint8", (2,)),
    "agent_held_slot": ("int8", (2,)),
    "agent_last_verb": ("uint8", (2,)),
    "agent_last_target": ("int8", (2,)),
    "agent_last_success": ("bool", (2,)),
    # What the helper did after this observation (to replay the episode), and the hidden pointer.
    "helper_action": ("int16", ()),
    "pointer": ("uint8", ()),
    # Labels of the window ending at this frame.
    "goal_kind": ("uint8", ()),  # types.GOAL_KINDS, Unknown included
    "goal_kind_true": ("uint8", ()),  # the same without the Unknown substitution
    "goal_object_slot": ("int8", ()),  # -1 for Wait
    "goal_object_type": ("uint8", ()),  # 0 for Wait
    "goal_receptacle_slot": ("int8", ()),  # -1 for goals without a receptacle
    "goal_receptacle_type": ("uint8", ()),
}
EPISODE_FIELDS: dict[str, tuple[str, tuple[int, ...]]] = {
    "episode_kitchen": ("int32", ()),
    "episode_seed": ("int64", ()),  # sample_training_episode(load_kitchen(kitchen), seed)
    "episode_task": ("uint8", ()),  # config.TASKS
    "episode_capability_type": ("uint8", ()),  # config.CAPABILITY_TYPES
    "episode_capability": ("float32", (6,)),
    "episode_goals": ("int8", (G, 3)),
    "episode_n_goals": ("uint8", ()),
    "episode_length": ("uint8", ()),  # steps before it ended (rows it has unless it was cut)
    "episode_terminated": ("bool", ()),  # task done within the step limit
}
FIELDS = {**ROW_FIELDS, **EPISODE_FIELDS}
_OBS_FIRST, _OBS_LAST = list(ROW_FIELDS).index("step"), list(ROW_FIELDS).index("agent_last_success")
OBSERVATION_FIELDS = tuple(list(ROW_FIELDS)[_OBS_FIRST : _OBS_LAST + 1])  # what a model may see
LABEL_FIELDS = tuple(k for k in ROW_FIELDS if k.startswith("goal_"))


class DatasetSchemaError(ValueError):
    """A dataset file of another format or schema version than this code reads."""


# --------------------------------------------------------------------------- the dataset


@dataclasses.dataclass(frozen=True, eq=False)
class Dataset:
    """Windows of helper observations with the main agent's labels (numpy arrays, see ROW_FIELDS).

    `arrays` holds every stored field; fields are also attributes (`ds.goal_kind`). Row i is the
    window ending at frame i; `window_rows()` / `frame_valid()` give its frames, `batch(rows)` the
    model input [B, window, ...] with padding frames zeroed.
    """

    arrays: dict[str, np.ndarray]
    header: dict[str, Any]

    def __post_init__(self) -> None:
        _validate_arrays(self.arrays)

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")

    def __len__(self) -> int:
        return self.n_windows

    # ---- sizes and per-window views
    @property
    def n_windows(self) -> int:
        return int(self.arrays["step"].shape[0])

    @property
    def n_episodes(self) -> int:
        return int(self.arrays["episode_seed"].shape[0])

    @property
    def window(self) -> int:
        return int(self.header["window"])

    @property
    def height(self) -> np.ndarray:
        return self.arrays["position"][..., 2]

    @property
    def kitchen(self) -> np.ndarray:
        return self.arrays["episode_kitchen"][self.arrays["episode"]]

    @property
    def task(self) -> np.ndarray:
        return self.arrays["episode_task"][self.arrays["episode"]]

    @property
    def capability(self) -> np.ndarray:
        return self.arrays["episode_capability"][self.arrays["episode"]]

    @property
    def capability_type(self) -> np.ndarray:
        return self.arrays["episode_capability_type"][self.arrays["episode"]]

    def window_rows(self, window: int | None = None) -> np.ndarray:
        """int64 [n, window]: rows of each window's frames, oldest first; -1 for padding."""
        return window_rows(self.arrays["step"], window or self.window)

    def frame_valid(self, window: int | None = None) -> np.ndarray:
        """bool [n, window]: which frames of each window are real (False = start-of-episode pad)."""
        return self.window_rows(window) >= 0

    def batch(self, rows: np.ndarray | Sequence[int], window: int | None = None) -> dict:
        """Model input for windows `rows`: observation fields as [B, window, ...] (floats as
        float32; padding frames all zero, slot fields -1 where -1 means none), `frame_valid`
        [B, window], the labels [B] and `capability` [B, 6] / `capability_type` [B]."""
        rows = np.asarray(rows, np.int64)
        frames = self.window_rows(window)[rows]
        valid = frames >= 0
        src = np.maximum(frames, 0)
        out: dict[str, np.ndarray] = {"frame_valid": valid}
        for name in OBSERVATION_FIELDS:
            x = self.arrays[name][src]
            pad = -1 if name in ("parent_slot", "agent_held_slot", "agent_last_target") else 0
            mask = valid.reshape(valid.shape + (1,) * (x.ndim - 2))
            x = np.where(mask, x, np.asarray(pad, x.dtype))
            out[name] = x.astype(np.float32) if x.dtype == np.float16 else x
        for name in LABEL_FIELDS:
            out[name] = self.arrays[name][rows]
        ep = self.arrays["episode"][rows]
        out["capability"] = self.arrays["episode_capability"][ep]
        out["capability_type"] = self.arrays["episode_capability_type"][ep]
        return out

    # ---- statistics
    def statistics(self) -> dict[str, Any]:
        """Counts and fractions per goal kind (with Unknown), true goal kind, capability type and
        task (over windows; episodes too for the latter two), per kitchen, and the Unknown share."""
        n = self.n_windows

        def counts(values: np.ndarray, names: Sequence[str]) -> dict[str, int]:
            c = np.bincount(values.astype(np.int64), minlength=len(names))
            return {name: int(c[i]) for i, name in enumerate(names)}

        def fractions(c: dict[str, int], total: int) -> dict[str, float]:
            return {k: (v / total if total else 0.0) for k, v in c.items()}

        goal = counts(self.arrays["goal_kind"], T.GOAL_KINDS)
        ep_used = np.unique(self.arrays["episode"])
        kitchens = self.kitchen
        return {
            "n_windows": n,
            "n_episodes": int(ep_used.size),
            "window": self.window,
            "goal_kind": goal,
            "goal_kind_fraction": fractions(goal, n),
            "goal_kind_true": counts(self.arrays["goal_kind_true"], T.GOAL_KINDS),
            "capability_type": counts(self.capability_type, config.CAPABILITY_TYPES),
            "capability_type_fraction": fractions(
                counts(self.capability_type, config.CAPABILITY_TYPES), n
            ),
            "capability_type_episodes": counts(
                self.arrays["episode_capability_type"][ep_used], config.CAPABILITY_TYPES
            ),
            "task": counts(self.task, config.TASKS),
            "task_fraction": fractions(counts(self.task, config.TASKS), n),
            "task_episodes": counts(self.arrays["episode_task"][ep_used], config.TASKS),
            "kitchen": {str(k): int(np.sum(kitchens == k)) for k in np.unique(kitchens)},
            "unknown_fraction": goal["Unknown"] / n if n else 0.0,
            "main_visible_frame_fraction": float(np.mean(self.arrays["agent_visible"][:, MAIN])),
            "padded_window_fraction": float(np.mean(self.arrays["step"] < self.window - 1)),
        }

    def statistics_table(self) -> str:
        """The paper's Table "Dataset Statistics" and the capability/task mix, as markdown."""
        s = self.statistics()
        n = s["n_windows"]
        h = self.header
        lines = [
            f"Dataset statistics: split {h.get('split')}, kitchens {_ranges(h.get('kitchens', []))}, "
            f"seed {h.get('seed')}, {n:,} windows of {s['window']} frames from "
            f"{s['n_episodes']:,} episodes; Unknown {s['unknown_fraction']:.1%}.",
            "",
            "| goal kind | windows | fraction | paper (label) |",
            "|---|---:|---:|---:|",
        ]
        for name in T.GOAL_KINDS:
            paper = f"{PAPER_GOAL_COUNTS[name]:,} ({PAPER_LABEL_NAMES.get(name, name)})"
            c = s["goal_kind"][name]
            lines.append(f"| {name} | {c:,} | {c / max(n, 1):.3f} | {paper} |")
        lines.append(f"| total | {n:,} | 1.000 | {sum(PAPER_GOAL_COUNTS.values()):,} |")
        for title, key, names in (
            ("capability type", "capability_type", config.CAPABILITY_TYPES),
            ("task", "task", config.TASKS),
        ):
            lines += ["", f"| {title} | windows | fraction | episodes |", "|---|---:|---:|---:|"]
            for name in names:
                c = s[key][name]
                lines.append(
                    f"| {name} | {c:,} | {c / max(n, 1):.3f} | {s[key + '_episodes'][name]:,} |"
                )
            lines.append(f"| total | {n:,} | 1.000 | {s['n_episodes']:,} |")
        return "\n".join(lines)

    # ---- files
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write a compressed .npz (the arrays in their stored dtypes plus a JSON `header` entry),
        atomically; the path is used as given."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        header = {**self.header, "statistics": self.statistics()}
        blob = np.frombuffer(json.dumps(header, sort_keys=True).encode(), np.uint8)
        buf = io.BytesIO()
        np.savez_compressed(buf, header=blob, **self.arrays)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(buf.getvalue())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Dataset:
        """Read a file written by `save`; a wrong format or schema version is a `DatasetSchemaError`."""
        path = Path(path)
        with np.load(path, allow_pickle=False) as z:
            if "header" not in z.files:
                raise DatasetSchemaError(f"{path}: not a {FORMAT} file (no header entry)")
            header = json.loads(bytes(z["header"]).decode())
            if header.get("format") != FORMAT:
                raise DatasetSchemaError(
                    f"{path}: format {header.get('format')!r}, expected {FORMAT!r}"
                )
            version = header.get("schema_version")
            if version != SCHEMA_VERSION:
                raise DatasetSchemaError(
                    f"{path}: dataset schema version {version!r}, but this code reads version "
                    f"{SCHEMA_VERSION}; rebuild it with `python -m models.dataset build --out "
                    f"{path}` (or check out the code that wrote it)"
                )
            missing = [k for k in FIELDS if k not in z.files]
            if missing:
                raise DatasetSchemaError(f"{path}: missing arrays {', '.join(missing)}")
            arrays = {k: z[k] for k in FIELDS}
        header.pop("statistics", None)
        return cls(arrays=arrays, header=header)


def _validate_arrays(arrays: dict[str, np.ndarray]) -> None:
    """Every field present with its dtype and shape; row and episode counts consistent."""
    missing = set(FIELDS) - set(arrays)
    extra = set(arrays) - set(FIELDS)
    if missing or extra:
        raise DatasetSchemaError(f"fields missing {sorted(missing)}, unexpected {sorted(extra)}")
    n, e = arrays["step"].shape[0], arrays["episode_seed"].shape[0]
    for name, (dtype, shape) in FIELDS.items():
        a = arrays[name]
        lead = n if name in ROW_FIELDS else e
        if a.dtype != np.dtype(dtype) or a.shape != (lead, *shape):
            raise DatasetSchemaError(
                f"field {name}: {a.dtype}{list(a.shape)}, expected {dtype}{[lead, *shape]}"
            )
    if n and (arrays["episode"].min() < 0 or arrays["episode"].max() >= e):
        raise DatasetSchemaError("field episode: index outside the episode tables")


def window_rows(step: np.ndarray, window: int) -> np.ndarray:
    """Rows of the frames of each window (oldest first), -1 before the episode's first step.

    Frames of an episode are consecutive rows starting at step 0, so frame i - j belongs to the
    same episode iff step[i] >= j."""
    i = np.arange(step.shape[0], dtype=np.int64)[:, None]
    back = np.arange(window - 1, -1, -1, dtype=np.int64)[None, :]  # window-1, ..., 0
    return np.where(step.astype(np.int64)[:, None] >= back, i - back, -1)


def assert_disjoint(train: Dataset, val: Dataset) -> None:
    """Raise if two datasets share a kitchen (train and validation must never overlap)."""
    shared = set(np.unique(train.kitchen).tolist()) & set(np.unique(val.kitchen).tolist())
    if shared:
        raise AssertionError(f"datasets share kitchens {sorted(shared)}")


# --------------------------------------------------------------------------- generation


def split_of(kitchens: Iterable[int]) -> str:
    """'train' (all in 0-19), 'val' (all in 20-29) or 'custom' (generated kitchens >= 30 with at
    most one of the two); mixing training and test kitchens is a ValueError."""
    ids = set(kitchens)
    train, test = ids & set(TRAIN_KITCHENS), ids & set(TEST_KITCHENS)
    if train and test:
        raise ValueError(
            f"kitchens mix training kitchens {sorted(train)} and test kitchens {sorted(test)}: "
            "a dataset is either training (0-19) or held-out validation (20-29), never both"
        )
    if ids <= set(TRAIN_KITCHENS):
        return "train"
    return "val" if ids <= set(TEST_KITCHENS) else "custom"


def episode_seed(dataset_seed: int, index: int) -> int:
    """The episode seed of episode `index` of a dataset (31-bit, hashed from both numbers)."""
    state = np.random.SeedSequence([_SEED_TAG, int(dataset_seed), int(index)]).generate_state(1)
    return int(state[0] >> 1)


def _record(obs) -> dict[str, jax.Array]:
    """The stored observation fields of one frame, cast to their stored dtypes."""
    main, helper = obs.main, obs.helper
    agents = lambda f: jnp.stack([getattr(main, f), getattr(helper, f)])  # noqa: E731
    raw = {
        "entity_type": obs.entity_type, "present": obs.present, "visible": obs.visible,
        "visible_to_main": obs.visible_to_main, "parent_type": obs.parent_type,
        "parent_slot": obs.parent_slot, "is_picked_up": obs.is_picked_up, "is_open": obs.is_open,
        "is_cooked": obs.is_cooked, "is_on": obs.is_on, "mass": obs.mass,
        "position": obs.position, "distance": obs.distance, "step": obs.step,
        "agent_visible": agents("visible"), "agent_position": agents("position"),
        "agent_yaw": agents("yaw"), "agent_held_type": agents("held_type"),
        "agent_held_slot": agents("held_slot"), "agent_last_verb": agents("last_verb"),
        "agent_last_target": agents("last_target"),
        "agent_last_success": agents("last_success"),
    }  # fmt: skip
    return {k: v.astype(ROW_FIELDS[k][0]) for k, v in raw.items()}


@functools.partial(jax.jit, static_argnames=("cfg",))
def _rollout(bank, eps, index, seed, cfg: config.EnvConfig):
    """Batched episodes to the step limit with a uniformly random helper over its action mask.
    Returns per step [B, STEPS, ...]: observation record, helper action, ended flag, pointer."""
    base = jax.random.key(seed)

    def one(ep, i):
        key = jax.random.fold_in(base, i)
        s0 = reset(bank, cfg, key, ep)

        def body(s, k):
            logits = jnp.where(s.obs.action_mask, 0.0, -jnp.inf)
            a = jax.random.categorical(k, logits).astype(jnp.int32)
            out = (_record(s.obs), a, s.terminated | s.truncated, s.world.pointer)
            return step(bank, cfg, s, a), out

        return jax.lax.scan(body, s0, jax.random.split(key, cfg.max_steps))[1]

    return jax.vmap(one)(eps, index)


def _auto_batch(n_windows: int) -> int:
    # Episodes yield ~20 rows each; a power of two keeps compiled shapes few.
    want = max(1, n_windows // 16)
    return int(min(1024, max(64, 1 << (want - 1).bit_length())))


def build_dataset(
    n_windows: int = DEFAULT_N_WINDOWS,
    kitchens: Iterable[int] = TRAIN_KITCHENS,
    seed: int = 0,
    window: int = DEFAULT_WINDOW,
    progress: Callable[[int, int], None] | None = None,
    *,
    batch_size: int | None = None,
) -> Dataset:
    """Generate `n_windows` windows on the kernel (see the module docstring).

    `kitchens`: kitchen ids (training 0-19 by default; 20-29 for the held-out validation set, by
    convention with seed 1). `progress(done, total)` is called after each batch of episodes.
    `batch_size` (episodes per compiled call) changes speed only, never the content.
    """
    if isinstance(n_windows, bool) or int(n_windows) != n_windows or n_windows < 1:
        raise ValueError(f"n_windows must be a positive integer, got {n_windows!r}")
    if isinstance(window, bool) or int(window) != window or not 1 <= window <= STEPS:
        raise ValueError(f"window must be an integer in 1..{STEPS}, got {window!r}")
    if isinstance(seed, bool) or int(seed) != seed or not 0 <= seed < 2**31:
        raise ValueError(f"seed must be an integer in 0..2**31-1, got {seed!r}")
    n_windows, window, seed = int(n_windows), int(window), int(seed)
    ids = sorted({int(k) for k in kitchens})
    if not ids:
        raise ValueError("no kitchens given")
    split = split_of(ids)
    env = SmartHelpEnv(ids)
    cfg = env.config
    B = int(batch_size or _auto_batch(n_windows))
    by_id = {k.seed: k for k in env.kitchens}

    def sample(start: int):
        idx = np.arange(start, start + B)
        kid = np.asarray(ids)[idx % len(ids)]
        seeds = np.asarray([episode_seed(seed, j) for j in idx], np.int64)
        eps = [
            sample_training_episode(by_id[int(k)], int(s)) for k, s in zip(kid, seeds, strict=True)
        ]
        return idx, seeds, env.episode(eps)

    chunks: list[dict[str, np.ndarray]] = []
    episodes: list[dict[str, np.ndarray]] = []
    total = 0
    if progress:
        progress(0, n_windows)
    nxt = sample(0)
    while total < n_windows:
        idx, seeds, arrays = nxt
        pending = _rollout(env.bank, arrays, jnp.asarray(idx, jnp.int32), seed, cfg)
        start = int(idx[-1]) + 1
        # Sample the next batch on the host while the device computes this one, unless this batch
        # will most likely finish the dataset (rows per episode so far, else at most STEPS).
        per_episode = 0.9 * total / int(idx[0]) if chunks else STEPS
        nxt = sample(start) if total + per_episode * B < n_windows else None
        rec, actions, ended, pointer = jax.device_get(pending)
        keep = ~ended  # [B, STEPS]; ended is monotone, so kept steps are each episode's prefix
        flat = keep.reshape(-1)
        rows = {k: v.reshape(B * STEPS, *v.shape[2:])[flat] for k, v in rec.items()}
        rows["episode"] = np.repeat(idx, STEPS)[flat].astype(np.int32)
        rows["helper_action"] = actions.reshape(-1)[flat].astype(np.int16)
        rows["pointer"] = pointer.reshape(-1)[flat].astype(np.uint8)
        n_rows = rows["step"].shape[0]
        if total + n_rows >= n_windows:  # cut: the first rows in episode order
            rows = {k: v[: n_windows - total] for k, v in rows.items()}
            last = int(rows["episode"][-1])
            n_eps = last - int(idx[0]) + 1
        else:
            n_eps = B
        chunks.append(rows)
        episodes.append(
            {
                "episode_kitchen": np.asarray(arrays.kitchen_id)[:n_eps].astype(np.int32),
                "episode_seed": seeds[:n_eps],
                "episode_task": np.asarray(arrays.task_id)[:n_eps].astype(np.uint8),
                "episode_capability_type": np.asarray(arrays.capability_type_id)[:n_eps].astype(
                    np.uint8
                ),
                "episode_capability": np.asarray(arrays.capability)[:n_eps].astype(np.float32),
                "episode_goals": np.asarray(arrays.goals)[:n_eps].astype(np.int8),
                "episode_n_goals": np.asarray(arrays.n_goals)[:n_eps].astype(np.uint8),
                "episode_length": keep.sum(1)[:n_eps].astype(np.uint8),
                # Ending before the step limit means finishing the task (truncation is at step 30).
                "episode_terminated": keep.sum(1)[:n_eps] < STEPS,
            }
        )
        total += rows["step"].shape[0]
        if progress:
            progress(min(total, n_windows), n_windows)
        if nxt is None and total < n_windows:
            nxt = sample(start)
    arrays = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    arrays.update({k: np.concatenate([c[k] for c in episodes]) for k in episodes[0]})
    arrays.update(_labels(arrays, window))
    used = set(np.unique(arrays["episode_kitchen"]).tolist())
    if not used <= set(ids):
        raise RuntimeError(f"generated kitchens {sorted(used)} outside the requested {ids}")
    split_of(used)  # raises if training and test kitchens were mixed
    header = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "split": split,
        "kitchens": ids,
        "seed": seed,
        "window": window,
        "n_windows": n_windows,
        "n_episodes": int(arrays["episode_seed"].shape[0]),
        "n_unknown": int(np.sum(arrays["goal_kind"] == T.G_UNKNOWN)),
        "max_steps": cfg.max_steps,
        "n_slots": N,
        "kitchen_generator_version": GENERATOR_VERSION,
        "kitchen_digests": {str(k.seed): k.digest() for k in env.kitchens},
        "goal_kinds": list(T.GOAL_KINDS),
        "tasks": list(config.TASKS),
        "capability_types": list(config.CAPABILITY_TYPES),
        "type_names": list(cat.TYPE_NAMES),
        "fields": {k: [d, list(s)] for k, (d, s) in FIELDS.items()},
        "helper_policy": "uniform over the observation's action_mask",
    }
    return Dataset(arrays=arrays, header=header)


def _labels(arrays: dict[str, np.ndarray], window: int) -> dict[str, np.ndarray]:
    """The goal labels of every row from its pointer and its episode's goals (numpy)."""
    ep = arrays["episode"]
    goals = arrays["episode_goals"].astype(np.int64)[ep]  # [n, G, 3]
    n_goals = arrays["episode_n_goals"].astype(np.int64)[ep]
    p = arrays["pointer"].astype(np.int64)
    has = p < n_goals
    g = goals[np.arange(ep.shape[0]), np.minimum(p, G - 1)]  # [n, 3]
    kind = np.where(has, g[:, 0], T.G_WAIT)
    obj = np.where(has, g[:, 1], -1)
    rec = np.where(has, g[:, 2], -1)
    etype = arrays["entity_type"].astype(np.int64)

    def type_at(slot: np.ndarray) -> np.ndarray:
        t = np.take_along_axis(etype, np.maximum(slot, 0)[:, None], axis=1)[:, 0]
        return np.where(slot >= 0, t, 0)

    rows = window_rows(arrays["step"], window)
    seen = arrays["agent_visible"][:, MAIN][np.maximum(rows, 0)] & (rows >= 0)
    unknown = ~seen.any(axis=1)
    return {
        "goal_kind": np.where(unknown, T.G_UNKNOWN, kind).astype(np.uint8),
        "goal_kind_true": kind.astype(np.uint8),
        "goal_object_slot": obj.astype(np.int8),
        "goal_object_type": type_at(obj).astype(np.uint8),
        "goal_receptacle_slot": rec.astype(np.int8),
        "goal_receptacle_type": type_at(rec).astype(np.uint8),
    }


def _ranges(ids: Sequence[int]) -> str:
    """[0, 1, 2, 5] -> '0-2,5'."""
    out: list[str] = []
    for k in sorted(ids):
        if out and out[-1][1] == k - 1:
            out[-1] = (out[-1][0], k)
        else:
            out.append((k, k))
    return ",".join(f"{a}-{b}" if a != b else f"{a}" for a, b in out)


# --------------------------------------------------------------------------- command line


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m models.dataset build --out FILE [--n N] [--split train|val] [--seed S]` and
    `python -m models.dataset stats FILE`."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    from benchmark.jaxcache import enable_compilation_cache

    parser = argparse.ArgumentParser(
        prog="python -m models.dataset", description=__doc__.split("\n")[0]
    )
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="generate a dataset and print its statistics table")
    b.add_argument("--out", required=True, type=Path, help="output .npz file")
    b.add_argument("--n", type=int, default=DEFAULT_N_WINDOWS, help="number of windows")
    b.add_argument("--split", choices=("train", "val"), default="train",
                   help="train: kitchens 0-19 (seed 0); val: held-out kitchens 20-29 (seed 1)")  # fmt: skip
    b.add_argument("--seed", type=int, default=None, help="dataset seed (default 0 train, 1 val)")
    b.add_argument("--window", type=int, default=DEFAULT_WINDOW)
    b.add_argument("--force", action="store_true", help="overwrite an existing file")
    s = sub.add_parser("stats", help="print the statistics table of a dataset file")
    s.add_argument("file", type=Path)
    args = parser.parse_args(argv)
    console, err = Console(), Console(stderr=True)

    if args.command == "stats":
        try:
            ds = Dataset.load(args.file)
        except (OSError, DatasetSchemaError) as e:
            err.print(f"[bold red]error:[/] {e}", highlight=False)
            return 2
        console.print(ds.statistics_table(), highlight=False, soft_wrap=True)
        return 0

    if args.out.exists() and not args.force:
        err.print(f"[bold red]error:[/] {args.out} exists (use --force)", highlight=False)
        return 2
    kitchens = TRAIN_KITCHENS if args.split == "train" else TEST_KITCHENS
    seed = args.seed if args.seed is not None else (0 if args.split == "train" else 1)
    enable_compilation_cache()
    t0 = time.perf_counter()
    columns = (TextColumn(f"{args.split} windows"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn())  # fmt: skip
    try:
        with Progress(*columns, console=err) as bar:
            task = bar.add_task("build", total=args.n)
            ds = build_dataset(
                args.n, kitchens, seed, args.window,
                progress=lambda done, total: bar.update(task, completed=done, total=total),
            )  # fmt: skip
    except ValueError as e:
        err.print(f"[bold red]error:[/] {e}", highlight=False)
        return 2
    elapsed = time.perf_counter() - t0
    path = ds.save(args.out)
    console.print(ds.statistics_table(), highlight=False, soft_wrap=True)
    size = path.stat().st_size / 2**20
    console.print(f"\nwrote {path} ({size:.1f} MiB) in {elapsed:.1f} s", highlight=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
