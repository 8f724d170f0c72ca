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
import functools
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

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
from benchmark.world.protocol import PROTOCOLS, get_protocol
from models.dataset_format import (
    DEFAULT_N_WINDOWS,
    DEFAULT_WINDOW,
    EPISODE_FIELDS,
    FIELDS,
    FORMAT,
    HELPER,
    LABEL_FIELDS,
    MAIN,
    OBSERVATION_FIELDS,
    ROW_FIELDS,
    SCHEMA_VERSION,
    Dataset,
    DatasetSchemaError,
    assert_disjoint,
    observation_from_batch,
    window_rows,
)

# The format's names are re-exported: `from models.dataset import Dataset` keeps working.
__all__ = [
    "DEFAULT_N_WINDOWS", "DEFAULT_WINDOW", "EPISODE_FIELDS", "FIELDS", "FORMAT", "HELPER",
    "LABEL_FIELDS", "MAIN", "OBSERVATION_FIELDS", "ROW_FIELDS", "SCHEMA_VERSION", "Dataset",
    "DatasetSchemaError", "assert_disjoint", "build_dataset", "episode_seed", "main",
    "observation_from_batch", "split_of", "window_rows",
]  # fmt: skip

N, G, STEPS = cat.N_SLOTS, config.MAX_GOALS, config.MAX_STEPS
_SEED_TAG = 0x5EED_0D5  # mixes into episode seeds so they differ from other samplers' seeds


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
            person = s.world.person  # what the person did in the step that led here
            out = (_record(s.obs), a, s.terminated | s.truncated, s.world.pointer,
                   person.goal, person.pause > 0)  # fmt: skip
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
    protocol: str = "v1",
) -> Dataset:
    """Generate `n_windows` windows on the kernel (see the module docstring).

    `protocol` ("v1" or "v2", `benchmark.world.protocol`): the person model, the helper's view of
    it (v2: the person's row drops out) and the episodes' goal rules; the header records it.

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
    proto = get_protocol(protocol)
    env = SmartHelpEnv(ids, proto.env_config())
    cfg = env.config
    B = int(batch_size or _auto_batch(n_windows))
    by_id = {k.seed: k for k in env.kitchens}

    def sample(start: int):
        idx = np.arange(start, start + B)
        kid = np.asarray(ids)[idx % len(ids)]
        seeds = np.asarray([episode_seed(seed, j) for j in idx], np.int64)
        eps = [
            sample_training_episode(by_id[int(k)], int(s), protocol=proto.rules)
            for k, s in zip(kid, seeds, strict=True)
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
        rec, actions, ended, pointer, person_goal, waited = jax.device_get(pending)
        keep = ~ended  # [B, STEPS]; ended is monotone, so kept steps are each episode's prefix
        flat = keep.reshape(-1)
        rows = {k: v.reshape(B * STEPS, *v.shape[2:])[flat] for k, v in rec.items()}
        rows["episode"] = np.repeat(idx, STEPS)[flat].astype(np.int32)
        rows["helper_action"] = actions.reshape(-1)[flat].astype(np.int16)
        rows["pointer"] = pointer.reshape(-1)[flat].astype(np.uint8)
        rows["_person_goal"] = person_goal.reshape(-1)[flat].astype(np.int8)  # label inputs only
        rows["_person_waited"] = waited.reshape(-1)[flat]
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
    for k in ("_person_goal", "_person_waited"):
        del arrays[k]
    used = set(np.unique(arrays["episode_kitchen"]).tolist())
    if not used <= set(ids):
        raise RuntimeError(f"generated kitchens {sorted(used)} outside the requested {ids}")
    split_of(used)  # raises if training and test kitchens were mixed
    header = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "split": split,
        "protocol": proto.name,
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
    """The goal labels of every row (numpy): the goal the person worked on in the step that led
    to the frame (`PersonState.goal`: protocol v2's person may move on to another object block),
    Wait where it paused (v2) or the task is done; the pointer's goal where no step was taken yet
    (and always for v1's expert, whose working goal is the pointer's)."""
    ep = arrays["episode"]
    goals = arrays["episode_goals"].astype(np.int64)[ep]  # [n, G, 3]
    n_goals = arrays["episode_n_goals"].astype(np.int64)[ep]
    p = arrays["pointer"].astype(np.int64)
    working = arrays.get("_person_goal", np.full(p.shape, -1)).astype(np.int64)
    waited = arrays.get("_person_waited", np.zeros(p.shape, bool))
    done = p >= n_goals
    p = np.where((working >= 0) & (working < n_goals) & ~done, working, p)
    has = (p < n_goals) & ~waited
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
    b.add_argument("--protocol", choices=sorted(PROTOCOLS), default="v1",
                   help="the person and observation model (benchmark/world/protocol.py)")  # fmt: skip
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
                protocol=args.protocol,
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
