"""Training and evaluation of the opponent model (issue 5 parts 3-4; SPEC 10).

Training (optax AdamW, warmup + cosine decay, gradient clipping) on a `models.dataset` dataset of
training kitchens 0-19. The loss is the sum of

* goal kind: cross-entropy with class weights (n_c / n)^-p normalised to mean 1 over the samples
  (`class_weight_power` p; 0.5 by default) against the skewed label mix (47 % Unknown, a few % On);
* goal object and receptacle: cross-entropy of the pointer logits over present slots, on windows
  that have such a label (object: every goal but Wait; receptacle: In/On). Labels are true in
  Unknown windows too; `unknown_slot_weight` scales those;
* capability type: cross-entropy (the 7 types are balanced by construction);
* capability vector: mean absolute error times `capability_weight`.

The frames of a dataset live on the device once; windows are gathered there per batch
(`window_rows`), so the host sends only row indices. With several devices (`devices`, default all:
`benchmark.sharding`), the dataset and parameters are replicated and each batch's rows (and so its
windows, forward and backward) are split over the devices, gradients all-reduced by XLA: the same
step on 1..N devices (`batch_size` must divide by their number). Every epoch ends with a resumable training
state (`state.msgpack`: params, optimizer state, epoch, RNG, config) and a metrics line in
`metrics.jsonl`; the final inference checkpoint is `opponent.msgpack` (float16 parameters, see
`models.checkpoint.save_opponent`). The checkpoint is the last epoch's: the held-out kitchens are the
test kitchens, so they are never used to choose it (their numbers in the log are for information).

Evaluation: `evaluate(model, params, dataset)` returns the summary (goal_kind_accuracy,
object_accuracy, receptacle_accuracy, capability_type_accuracy, capability_mae, and more) and the
confusion matrix; `save_confusion_png` draws it with matplotlib (Agg).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import serialization

from benchmark import config
from benchmark import sharding as sh
from benchmark.world import types as T
from models.checkpoint import save_opponent
from models.dataset_format import Dataset, observation_from_batch
from models.losses import opponent_loss_parts, opponent_total
from models.opponent import N_GOAL_KINDS, OpponentConfig, OpponentModel, init_params

CONFIG_PATH = Path(__file__).resolve().parent / "configs" / "opponent.json"
STATE_FORMAT = "smart-help-opponent-train-state"
SUMMARY_KEYS = (
    "goal_kind_accuracy",
    "object_accuracy",
    "receptacle_accuracy",
    "capability_type_accuracy",
    "capability_mae",
)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters (models/configs/opponent.json holds the ones of the committed checkpoint)."""

    model: OpponentConfig = OpponentConfig()
    protocol: str = "v1"  # the datasets' person and observation model (models.dataset)
    train_windows: int = 60_024
    train_seed: int = 0
    val_windows: int = 20_000
    val_seed: int = 1
    epochs: int = 30
    batch_size: int = 256
    lr: float = 3e-4
    warmup_steps: int = 500
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    class_weight_power: float = 0.5
    unknown_slot_weight: float = 1.0
    capability_weight: float = 2.0
    seed: int = 0
    eval_batch_size: int = 1024

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        d = {k: v for k, v in d.items() if not k.startswith("_")}  # "_comment" keys
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown training config keys: {', '.join(sorted(unknown))}")
        model = OpponentConfig.from_dict(d.pop("model", {}))
        return cls(model=model, **d)

    @classmethod
    def load(cls, path: str | Path | None = None) -> TrainConfig:
        path = Path(path) if path is not None else CONFIG_PATH
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except FileNotFoundError:
            raise ValueError(f"training config {path} not found") from None
        except (json.JSONDecodeError, TypeError) as e:
            raise ValueError(f"training config {path} is not valid: {e}") from None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- data on the device


@dataclasses.dataclass(frozen=True)
class DeviceData:
    """A dataset's frames (Observation leaves [n, ...]) and labels on the device."""

    frames: Any  # Observation with leaves [n, ...]
    window_rows: jax.Array  # int32 [n, W], -1 = padding
    labels: dict[
        str, jax.Array
    ]  # goal_kind, goal_object_slot, goal_receptacle_slot [n], capability
    n: int

    @classmethod
    def from_dataset(cls, ds: Dataset, window: int) -> DeviceData:
        rows = {k: ds.arrays[k] for k in ds.arrays if not k.startswith("episode")}
        rows["frame_valid"] = np.ones(ds.n_windows, bool)
        for k in ("position", "mass", "distance", "agent_position", "agent_yaw"):
            rows[k] = rows[k].astype(np.float32)
        frames, _ = observation_from_batch(rows)
        labels = {
            "goal_kind": ds.goal_kind.astype(np.int32),
            "object": ds.goal_object_slot.astype(np.int32),
            "receptacle": ds.goal_receptacle_slot.astype(np.int32),
            "capability": ds.capability.astype(np.float32),
            "capability_type": ds.capability_type.astype(np.int32),
        }
        return cls(
            frames=jax.device_put(frames),
            window_rows=jnp.asarray(ds.window_rows(window), jnp.int32),
            labels={k: jnp.asarray(v) for k, v in labels.items()},
            n=ds.n_windows,
        )


def gather(data: DeviceData, rows: jax.Array):
    """(window Observation [B, W, ...], frame_valid [B, W], labels [B]) of windows `rows`."""
    idx = data.window_rows[rows]
    window = jax.tree_util.tree_map(lambda x: x[jnp.maximum(idx, 0)], data.frames)
    labels = {k: v[rows] for k, v in data.labels.items()}
    return window, idx >= 0, labels


def class_weights(goal_kind: np.ndarray, power: float) -> np.ndarray:
    """Per-class weights (n_c / n)^-power, 0 for absent classes, normalised so that the mean
    weight over the samples is 1."""
    counts = np.bincount(goal_kind, minlength=N_GOAL_KINDS).astype(np.float64)
    freq = counts / counts.sum()
    w = np.where(counts > 0, np.power(np.maximum(freq, 1e-12), -power), 0.0)
    return (w / np.sum(w * freq)).astype(np.float32)


# --------------------------------------------------------------------------- training


def make_optimizer(tc: TrainConfig, total_steps: int) -> optax.GradientTransformation:
    sched = optax.warmup_cosine_decay_schedule(
        0.0,
        tc.lr,
        min(tc.warmup_steps, max(total_steps // 10, 1)),
        max(total_steps, 2),
        tc.lr * 0.02,
    )
    return optax.chain(
        optax.clip_by_global_norm(tc.grad_clip), optax.adamw(sched, weight_decay=tc.weight_decay)
    )


def make_train_step(model: OpponentModel, tx, tc: TrainConfig, kind_w: jax.Array, mesh=None):
    """The jitted step (params, opt_state, dataset arrays, rows, key) -> (params, opt_state,
    losses). With a `mesh`, the batch is split over its devices and the outputs replicated."""
    rep = None if mesh is None else sh.replicated(mesh)

    def loss_fn(params, window, fv, labels, key):
        out = model.apply({"params": params}, window, fv, train=True, rngs={"dropout": key})
        parts = opponent_loss_parts(out, labels, kind_w, tc.unknown_slot_weight)
        return opponent_total(parts, tc.capability_weight), parts

    @functools.partial(jax.jit, out_shardings=None if mesh is None else (rep, rep, rep))
    def train_step(params, opt_state, data_frames, data_rows, data_labels, rows, key):
        data = DeviceData(data_frames, data_rows, data_labels, 0)
        window, fv, labels = gather(data, rows)
        if mesh is not None:  # the batch's windows stay split like its rows
            window, fv, labels = sh.constrain_batch((window, fv, labels), mesh)
        (loss, parts), grads = jax.value_and_grad(loss_fn, has_aux=True)(
            params, window, fv, labels, key
        )
        updates, opt_state = tx.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        return params, opt_state, {"loss": loss, **parts}

    return train_step


def _state_blob(params, opt_state, epoch: int, step: int, key, tc: TrainConfig) -> bytes:
    return serialization.msgpack_serialize(
        {
            "format": STATE_FORMAT,
            "config_digest": tc.digest(),
            "config": json.dumps(tc.to_dict(), sort_keys=True),
            "epoch": epoch,
            "step": step,
            "key": np.asarray(jax.random.key_data(key)),
            "params": serialization.to_state_dict(jax.device_get(params)),
            "opt_state": serialization.to_state_dict(jax.device_get(opt_state)),
        }
    )


def _restore_state(path: Path, params, opt_state, tc: TrainConfig):
    try:
        blob = serialization.msgpack_restore(path.read_bytes())
    except Exception as e:
        raise ValueError(
            f"training state {path} is corrupt ({type(e).__name__}); delete it"
        ) from None
    if blob.get("format") != STATE_FORMAT:
        raise ValueError(f"{path} is not an opponent training state")
    if blob.get("config_digest") != tc.digest():
        raise ValueError(
            f"{path} was written with another training config; use a new --out or the same config"
        )
    params = serialization.from_state_dict(params, blob["params"])
    opt_state = serialization.from_state_dict(opt_state, blob["opt_state"])
    key = jax.random.wrap_key_data(jnp.asarray(blob["key"]))
    return params, opt_state, int(blob["epoch"]), int(blob["step"]), key


def train(
    tc: TrainConfig,
    train_ds: Dataset,
    out_dir: str | Path,
    val_ds: Dataset | None = None,
    *,
    resume: bool = False,
    stop_after: int | None = None,
    progress: Callable[[dict], None] | None = None,
    log: Callable[[str], None] | None = None,
    devices: int | None = None,
) -> dict[str, Any]:
    """Train on `train_ds` (on `devices` devices, None: all), writing `state.msgpack`, `metrics.jsonl`, `opponent.msgpack` and
    `train_summary.json` to `out_dir`. `resume` continues from `state.msgpack` (same config);
    `stop_after` ends this call after that many epochs (the schedule stays the full run's). `progress(info)` is called after every step with
    {step, total_steps, epoch, loss, kind_acc}. Returns the training summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log = log or (lambda s: None)
    model = OpponentModel(tc.model)
    mesh = sh.data_mesh(devices)
    sh.check_divisible(tc.batch_size, mesh, "batch_size")
    data = DeviceData.from_dataset(train_ds, tc.model.window)
    frames, window_rows, labels = sh.replicate((data.frames, data.window_rows, data.labels), mesh)
    data = DeviceData(frames, window_rows, labels, data.n)
    steps_per_epoch = max(data.n // tc.batch_size, 1)
    total_steps = steps_per_epoch * tc.epochs
    tx = make_optimizer(tc, total_steps)
    kind_w_np = class_weights(train_ds.goal_kind.astype(np.int64), tc.class_weight_power)
    kind_w = jnp.asarray(kind_w_np)
    params = init_params(model, tc.seed)
    opt_state = tx.init(params)
    key = jax.random.key(tc.seed + 1)
    epoch0, step = 0, 0
    state_path = out / "state.msgpack"
    metrics_path = out / "metrics.jsonl"
    if resume and state_path.exists():
        params, opt_state, epoch0, step, key = _restore_state(state_path, params, opt_state, tc)
        log(f"resumed from {state_path} at epoch {epoch0} (step {step})")
    elif metrics_path.exists():
        metrics_path.unlink()
    params, opt_state, key = sh.replicate((params, opt_state, key), mesh)
    train_step = make_train_step(model, tx, tc, kind_w, mesh)
    log_every = max(1, steps_per_epoch // 20)
    rng = np.random.default_rng(tc.seed)
    for _ in range(epoch0):  # the same shuffles as an uninterrupted run
        rng.permutation(data.n)
    t_start = time.perf_counter()
    wall_prev = _previous_wall(metrics_path) if resume else 0.0
    last = tc.epochs if stop_after is None else min(tc.epochs, epoch0 + stop_after)
    for epoch in range(epoch0, last):
        perm = rng.permutation(data.n)
        sums: dict[str, float] = {}
        n_logged = 0
        t0 = time.perf_counter()
        for i in range(steps_per_epoch):
            rows = perm[i * tc.batch_size : (i + 1) * tc.batch_size].astype(np.int32)
            rows = sh.shard_batch(rows, mesh)
            key, sub = jax.random.split(key)
            params, opt_state, m = train_step(
                params, opt_state, data.frames, data.window_rows, data.labels, rows, sub
            )
            step += 1
            if i % log_every == 0 or i == steps_per_epoch - 1:  # syncs the device: not every step
                m = {k: float(v) for k, v in jax.device_get(m).items()}
                for k, v in m.items():
                    sums[k] = sums.get(k, 0.0) + v
                n_logged += 1
                if progress is not None:
                    progress({"step": step, "total_steps": total_steps, "epoch": epoch + 1, **m})
        jax.block_until_ready(params)
        row: dict[str, Any] = {
            "epoch": epoch + 1,
            "step": step,
            "epoch_seconds": round(time.perf_counter() - t0, 3),
            "wall_seconds": round(wall_prev + time.perf_counter() - t_start, 3),
            **{f"train_{k}": v / n_logged for k, v in sums.items()},
        }
        if val_ds is not None:
            summary, _ = evaluate(model, params, val_ds, tc.eval_batch_size)
            row.update({f"val_{k}": summary[k] for k in (*SUMMARY_KEYS, "goal_kind_accuracy_seen")})
        with metrics_path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        state_path.write_bytes(_state_blob(params, opt_state, epoch + 1, step, key, tc))
        log(
            f"epoch {epoch + 1}/{tc.epochs}: loss {row.get('train_loss', float('nan')):.3f}"
            + (f", val goal-kind acc {row['val_goal_kind_accuracy']:.3f}" if val_ds else "")
        )
    wall = wall_prev + time.perf_counter() - t_start
    meta = {
        "train_config": tc.to_dict(),
        "train_dataset": {
            k: train_ds.header.get(k)
            for k in ("split", "protocol", "kitchens", "seed", "n_windows")
        },
        "class_weights": dict(zip(T.GOAL_KINDS, kind_w_np.tolist(), strict=True)),
        "label_counts": train_ds.statistics()["goal_kind"],
        "steps": step,
        "train_wall_seconds": round(wall, 1),
        "device": str(jax.devices()[0].device_kind),
    }
    save_opponent(out / "opponent.msgpack", tc.model, params, meta)
    (out / "train_summary.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta


def _previous_wall(metrics_path: Path) -> float:
    if not metrics_path.exists():
        return 0.0
    lines = [ln for ln in metrics_path.read_text().splitlines() if ln.strip()]
    return float(json.loads(lines[-1]).get("wall_seconds", 0.0)) if lines else 0.0


# --------------------------------------------------------------------------- evaluation


def predict(
    model: OpponentModel, params, ds: Dataset, batch_size: int = 1024
) -> dict[str, np.ndarray]:
    """Model outputs on every window of `ds` (numpy): kind/object/receptacle/capability-type
    probabilities' argmax, kind probabilities and the capability vector."""
    data = DeviceData.from_dataset(ds, model.cfg.window)

    @jax.jit
    def fwd(params, frames, wrows, labels, rows):
        window, fv, _ = gather(DeviceData(frames, wrows, labels, 0), rows)
        o = model.apply({"params": params}, window, fv)
        return {
            "kind_probs": jax.nn.softmax(o.goal_kind_logits, -1),
            "object": jnp.argmax(o.object_logits, -1),
            "receptacle": jnp.argmax(o.receptacle_logits, -1),
            "capability_type": jnp.argmax(o.capability_type_logits, -1),
            "capability": o.capability,
        }

    outs = []
    n = data.n
    for start in range(0, n, batch_size):
        rows = np.arange(start, start + batch_size) % n  # fixed shape: wrap the last batch
        o = jax.device_get(
            fwd(params, data.frames, data.window_rows, data.labels, jnp.asarray(rows))
        )
        outs.append({k: v[: min(batch_size, n - start)] for k, v in o.items()})
    return {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}


def metrics_from_predictions(pred: dict[str, np.ndarray], ds: Dataset) -> tuple[dict, np.ndarray]:
    """The summary (see module docstring; definitions in docs/opponent.md) and the goal-kind
    confusion matrix [true, predicted] (counts)."""
    kind = ds.goal_kind.astype(np.int64)
    kind_pred = np.argmax(pred["kind_probs"], -1)
    seen = kind != T.G_UNKNOWN
    obj, rec = ds.goal_object_slot.astype(np.int64), ds.goal_receptacle_slot.astype(np.int64)
    has_obj, has_rec = (obj >= 0) & seen, (rec >= 0) & seen
    conf = np.zeros((N_GOAL_KINDS, N_GOAL_KINDS), np.int64)
    np.add.at(conf, (kind, kind_pred), 1)
    mean = lambda x: float(np.mean(x)) if x.size else float("nan")  # noqa: E731
    cap_err = np.abs(pred["capability"] - ds.capability)
    per_class = {
        name: (mean(kind_pred[kind == i] == i) if np.any(kind == i) else None)
        for i, name in enumerate(T.GOAL_KINDS)
    }
    ctype = ds.capability_type.astype(np.int64)
    summary = {
        "n_windows": int(kind.size),
        "goal_kind_accuracy": mean(kind_pred == kind),
        "object_accuracy": mean(pred["object"][has_obj] == obj[has_obj]),
        "receptacle_accuracy": mean(pred["receptacle"][has_rec] == rec[has_rec]),
        "capability_type_accuracy": mean(pred["capability_type"] == ctype),
        "capability_mae": float(np.mean(cap_err)),
        # Extras: where the numbers come from.
        "goal_kind_accuracy_seen": mean(kind_pred[seen] == kind[seen]),
        "unknown_accuracy": mean(kind_pred[~seen] == kind[~seen]),
        "unknown_fraction": mean(~seen),
        "goal_kind_balanced_accuracy": mean(
            np.asarray([v for v in per_class.values() if v is not None])
        ),
        "goal_kind_per_class_accuracy": per_class,
        "goal_kind_counts": {n: int(np.sum(kind == i)) for i, n in enumerate(T.GOAL_KINDS)},
        "object_accuracy_all": mean(pred["object"][obj >= 0] == obj[obj >= 0]),
        "receptacle_accuracy_all": mean(pred["receptacle"][rec >= 0] == rec[rec >= 0]),
        "n_object_windows": int(has_obj.sum()),
        "n_receptacle_windows": int(has_rec.sum()),
        "capability_mae_per_dim": dict(
            zip(config.CAPABILITY_NAMES, np.mean(cap_err, 0).tolist(), strict=True)
        ),
        "capability_type_per_class_accuracy": {
            n: mean(pred["capability_type"][ctype == i] == i)
            for i, n in enumerate(config.CAPABILITY_TYPES)
        },
    }
    return summary, conf


def evaluate(
    model: OpponentModel, params, ds: Dataset, batch_size: int = 1024
) -> tuple[dict, np.ndarray]:
    """Summary and confusion matrix of the model on dataset `ds`."""
    return metrics_from_predictions(predict(model, params, ds, batch_size), ds)


def save_confusion_png(conf: np.ndarray, path: str | Path, title: str) -> Path:
    """The goal-kind confusion matrix (rows = true, normalised per row) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = conf.sum(1, keepdims=True)
    norm = np.where(rows > 0, conf / np.maximum(rows, 1), 0.0)
    fig, ax = plt.subplots(figsize=(7.5, 6.5), dpi=120)
    im = ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(N_GOAL_KINDS), T.GOAL_KINDS, rotation=45, ha="right")
    ax.set_yticks(
        range(N_GOAL_KINDS),
        [f"{k} ({int(n)})" for k, n in zip(T.GOAL_KINDS, rows[:, 0], strict=True)],
    )
    for i in range(N_GOAL_KINDS):
        for j in range(N_GOAL_KINDS):
            if conf[i, j]:
                ax.text(j, i, f"{norm[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        color="white" if norm[i, j] > 0.5 else "black")  # fmt: skip
    ax.set_xlabel("predicted")
    ax.set_ylabel("true (windows)")
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- goal predictors


def row_observation(ds: Dataset, i: int):
    """Frame i of a dataset as the helper's numpy `Observation` (the action mask, not stored, is
    all False)."""
    from benchmark.world import types as TT

    rows = {k: ds.arrays[k][i] for k in ds.arrays if not k.startswith("episode")}
    for k in ("position", "mass", "distance", "agent_position", "agent_yaw"):
        rows[k] = rows[k].astype(np.float32)
    rows["frame_valid"] = np.ones((), bool)
    obs, _ = observation_from_batch(rows)
    return obs.replace(action_mask=np.zeros(TT.N_ACTIONS, bool))


def evaluate_predictor(
    predictor,
    ds: Dataset,
    max_episodes: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Replay the dataset's episodes through a GoalPredictor (reset / update per step /
    goal_distribution / capability_estimate) and score its most probable goal against the labels.

    A predictor never answers Unknown, so its goal kind is scored against the true current goal
    kind (`goal_kind_true`) on every window (`goal_kind_accuracy`) and on the windows in which the
    main agent was seen (`goal_kind_accuracy_seen`, comparable with the model's number of that
    name); object / receptacle accuracy on seen windows that have one, as for the model."""
    from benchmark.kitchens import load_kitchen
    from benchmark.world.public import EpisodeInfo

    eps = np.unique(ds.episode)
    if max_episodes is not None:
        eps = eps[:max_episodes]
    infos: dict[int, Any] = {}
    hits: dict[str, list[bool]] = {
        k: [] for k in ("kind", "kind_seen", "object", "receptacle", "ctype")
    }
    mae: list[float] = []
    t0 = time.perf_counter()
    n_steps = 0
    for j, e in enumerate(eps):
        kid = int(ds.episode_kitchen[e])
        if kid not in infos:
            infos[kid] = EpisodeInfo.from_kitchen(load_kitchen(kid))
        predictor.reset(infos[kid])
        for i in np.flatnonzero(ds.episode == e):
            predictor.update(row_observation(ds, int(i)))
            n_steps += 1
            dist = predictor.goal_distribution()
            (kind, obj, rec), _ = (
                max(dist, key=lambda gp: gp[1]) if dist else ((T.G_WAIT, -1, -1), 1.0)
            )
            seen = int(ds.goal_kind[i]) != T.G_UNKNOWN
            hits["kind"].append(kind == int(ds.goal_kind_true[i]))
            if seen:
                hits["kind_seen"].append(kind == int(ds.goal_kind_true[i]))
                if ds.goal_object_slot[i] >= 0:
                    hits["object"].append(obj == int(ds.goal_object_slot[i]))
                if ds.goal_receptacle_slot[i] >= 0:
                    hits["receptacle"].append(rec == int(ds.goal_receptacle_slot[i]))
            cap = predictor.capability_estimate()
            if cap is not None:
                hits["ctype"].append(
                    int(np.argmax(cap["type_probs"])) == int(ds.capability_type[i])
                )
                mae.append(float(np.mean(np.abs(np.asarray(cap["vector"]) - ds.capability[i]))))
        if progress:
            progress(j + 1, len(eps))
    mean = lambda x: float(np.mean(x)) if len(x) else None  # noqa: E731
    return {
        "n_episodes": int(len(eps)),
        "n_windows": n_steps,
        "n_seen_windows": len(hits["kind_seen"]),
        "n_object_windows": len(hits["object"]),
        "n_receptacle_windows": len(hits["receptacle"]),
        "goal_kind_accuracy": mean(hits["kind"]),
        "goal_kind_accuracy_seen": mean(hits["kind_seen"]),
        "object_accuracy": mean(hits["object"]),
        "receptacle_accuracy": mean(hits["receptacle"]),
        "capability_type_accuracy": mean(hits["ctype"]),
        "capability_mae": mean(mae),
        "seconds_per_step": round((time.perf_counter() - t0) / max(n_steps, 1), 5),
    }
