"""Training the helping policies: config files, phases (progressive learning), checkpoints, resume,
learning curves (CSV + PNG) and a rich progress bar (SPEC 10; paper sections 5.1, 5.4).

A config (`models/configs/policy/<name>.json`, every hyperparameter and seed recorded) names the
policy architecture, the opponent-model input, the base PPO settings and a list of phases; each
phase overrides PPO settings (λe, learning rate, number of updates). Progressive learning = a
phase with λe = 0 then a phase with λe = 1 and a smaller learning rate; the optimizer's moments carry
over between phases (only the learning rate changes). A config may start from another config's
final parameters (`init_from`, e.g. `ours` continues `basemodel` with its phase 2; that run is
trained first if its output is missing) or from a trained checkpoint (`init_checkpoint`, e.g. a
protocol-v1 policy to fine-tune on v2).

Outputs under `<out>/<name>/`: `state.msgpack` (resumable: parameters, optimizer, phase/update
counters, RNG), `curve.csv` (one row per update), `curve.png`, `config.json` and the inference
checkpoint `policy_<name>.msgpack` (float16 parameters + the config), which `agents.learned` loads.
Resuming restores parameters, optimizer, counters and RNG; the environments restart with fresh
episodes.

    benchmark train policy --config models/configs/policy/ours.json
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from benchmark.world.protocol import get_protocol
from models.checkpoint import ConfigError, make_opponent, read_policy, save_policy
from models.policy import PolicyConfig
from models.ppo import PPO, PPOConfig, kitchen_env, metrics_to_host, parse_kitchens, pool_episodes
from models.step_limits import read_limits

# Re-exported for `models.cli_policy` and scripts that train from this module's names.
__all__ = ["ConfigError", "load_config", "make_opponent", "read_policy", "save_policy", "train"]

CONFIG_DIR = Path(__file__).resolve().parent / "configs" / "policy"
CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
DEFAULT_OUT = Path("results") / "policy"
CSV_FIELDS = (
    "phase", "update", "total_update", "env_steps", "wall_s", "lambda_e", "lr", "episodes",
    "return", "success", "hn", "helper_goals", "unnecessary_goals", "reward_per_step",
    "policy_loss", "value_loss", "entropy", "approx_kl",
)  # fmt: skip
_TOP_KEYS = {
    "name", "description", "agent", "seed", "kitchens", "pool_size", "policy", "opponent", "ppo",
    "phases", "init_from", "init_checkpoint", "checkpoint_every", "protocol", "step_limits",
    "pool_seed",
}  # fmt: skip


# --------------------------------------------------------------------------- configs


def load_config(path: str | Path) -> dict[str, Any]:
    """Read and check a config file (returns the dict with `kitchens` as a list)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {path} not found (see models/configs/policy/)")
    try:
        cfg = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ConfigError(f"config file {path} is not valid JSON: {e}") from None
    unknown = set(cfg) - _TOP_KEYS
    if unknown:
        raise ConfigError(f"{path}: unknown keys {sorted(unknown)}; valid: {sorted(_TOP_KEYS)}")
    for key in ("name", "policy", "ppo", "phases"):
        if key not in cfg:
            raise ConfigError(f"{path}: missing key {key!r}")
    if not cfg["phases"]:
        raise ConfigError(f"{path}: 'phases' is empty")
    cfg["kitchens"] = parse_kitchens(cfg.get("kitchens", "0-19"))
    cfg.setdefault("seed", 0)
    cfg.setdefault("pool_size", 8192)
    cfg.setdefault("opponent", None)
    cfg.setdefault("init_from", None)
    cfg.setdefault("init_checkpoint", None)
    if cfg["init_from"] and cfg["init_checkpoint"]:
        raise ConfigError(f"{path}: give init_from or init_checkpoint, not both")
    cfg.setdefault("checkpoint_every", 25)
    cfg.setdefault("protocol", "v1")
    cfg.setdefault("step_limits", None)
    cfg.setdefault("pool_seed", cfg["seed"])
    cfg["_path"] = str(path)
    try:
        proto = get_protocol(cfg["protocol"])
    except ValueError as e:
        raise ConfigError(f"{path}: {e}") from None
    if cfg["step_limits"] is not None and proto.slack is None:
        raise ConfigError(f"{path}: protocol {proto.name} has a fixed step limit; drop step_limits")
    try:
        PolicyConfig.from_dict(cfg["policy"])
        for ph in cfg["phases"]:
            phase_ppo(cfg, ph)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{path}: {e}") from None
    return cfg


def phase_ppo(cfg: dict, phase: dict) -> PPOConfig:
    """The PPO settings of one phase: the config's `ppo` overridden by the phase's fields."""
    over = {k: v for k, v in phase.items() if k != "name"}
    return PPOConfig.from_dict({**cfg["ppo"], **over})


def training_pool(cfg: dict):
    """(kernel env under the config's protocol, its pool of training episodes): `pool_size`
    episodes from `pool_seed` on the config's kitchens, with the step limits of the config's
    `step_limits` file (protocol v2; path relative to the config's directory)."""
    proto = get_protocol(cfg["protocol"])
    env = kitchen_env(cfg["kitchens"], proto.env_config())
    size, pool_seed = int(cfg["pool_size"]), int(cfg["pool_seed"])
    episodes = pool_episodes(env.kitchens, size, pool_seed, proto.rules)
    if cfg["step_limits"] is not None:
        path = Path(cfg["_path"]).parent / cfg["step_limits"]
        try:
            limits = read_limits(path, cfg["kitchens"], size, pool_seed, proto.name, episodes)
        except ValueError as e:
            raise ConfigError(f"{cfg['_path']}: {e}") from None
        episodes = [
            dataclasses.replace(e, max_steps=m) for e, m in zip(episodes, limits, strict=True)
        ]
    return env, env.episode(episodes)


# --------------------------------------------------------------------------- resumable state


def _state_dict(tree: Any) -> Any:
    return serialization.to_state_dict(jax.device_get(tree))


def save_state(path: Path, rs, progress: dict) -> None:
    blob = {
        "params": _state_dict(rs.params),
        "opt_state": _state_dict(rs.opt_state),
        "key": np.asarray(jax.random.key_data(rs.key)),
        "progress": json.dumps(progress),
    }
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(serialization.msgpack_serialize(blob))
    tmp.replace(path)


def load_state(path: Path, rs):
    blob = serialization.msgpack_restore(path.read_bytes())
    params = serialization.from_state_dict(rs.params, blob["params"])
    opt_state = serialization.from_state_dict(rs.opt_state, blob["opt_state"])
    key = jax.random.wrap_key_data(jnp.asarray(blob["key"]))
    return rs.replace(params=params, opt_state=opt_state, key=key), json.loads(blob["progress"])


# --------------------------------------------------------------------------- curves


def _read_csv(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def plot_curve(csv_path: Path, png_path: Path, title: str = "") -> Path | None:
    """Learning curves (return, success, HN, unnecessary goals, entropy) from a curve CSV; returns
    None when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    rows = _read_csv(csv_path)
    if not rows:
        return None
    x = np.asarray([float(r["env_steps"]) for r in rows])
    panels = (("return", "episode return"), ("success", "success rate"), ("hn", "HN (train)"),
              ("unnecessary_goals", "unnecessary goals / ep"), ("entropy", "policy entropy"))  # fmt: skip
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2))
    phase = np.asarray([r["phase"] for r in rows])
    for ax, (key, label) in zip(axes, panels, strict=True):
        y = np.asarray([float(r[key]) for r in rows])
        k = max(1, len(y) // 50)
        smooth = np.convolve(y, np.ones(k) / k, mode="same") if len(y) > k else y
        ax.plot(x, y, alpha=0.3, color="C0")
        ax.plot(x, smooth, color="C0")
        for i in range(1, len(phase)):
            if phase[i] != phase[i - 1]:
                ax.axvline(x[i], color="k", ls="--", lw=0.8)
        ax.set_title(label)
        ax.set_xlabel("env steps")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)
    return png_path


# --------------------------------------------------------------------------- training


def _resolve_init(cfg: dict, out_root: Path, train_kw: dict) -> Path:
    """The inference checkpoint of the config `init_from` names (trained first if missing)."""
    name = cfg["init_from"]
    base = Path(cfg["_path"]).parent / f"{name}.json"
    ckpt = out_root / name / f"policy_{name}.msgpack"
    if not ckpt.is_file():
        train(base, out_root=out_root, **train_kw)
    return ckpt


def train(
    config_path: str | Path,
    out_root: str | Path = DEFAULT_OUT,
    *,
    resume: bool = True,
    n_envs: int | None = None,
    updates_scale: float = 1.0,
    checkpoint: str | Path | None = None,
    max_minutes: float | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
    devices: int | None = None,
    seed: int | None = None,
) -> Path:
    """Train the config's phases; returns the inference checkpoint path (`<out>/<name>/`).

    `devices`: how many devices PPO splits its envs over (None: all; `models.ppo`).
    `n_envs` and `updates_scale` shrink a run (CPU smoke runs); they are recorded in the outputs.
    `checkpoint` also copies the final inference checkpoint there (e.g. models/checkpoints/).
    `max_minutes` caps this run's training wall-clock (its own phases; a phase cut short is
    recorded in the curve and the checkpoint's metadata, and the next phase still runs).
    `seed` replaces the config's training seed (parameters, rollouts; the pool stays the config's
    `pool_seed`): training-seed replicas, each under its own `out_root`."""
    cfg = load_config(config_path)
    if seed is not None:
        cfg["seed"] = int(seed)
    out_root = Path(out_root)
    name = cfg["name"]
    out = out_root / name
    out.mkdir(parents=True, exist_ok=True)
    overrides = {"n_envs": n_envs, "updates_scale": updates_scale, "max_minutes": max_minutes,
                 "seed": seed}  # fmt: skip
    phases = []
    for ph in cfg["phases"]:
        p = phase_ppo(cfg, ph)
        p = dataclasses.replace(
            p, n_envs=n_envs or p.n_envs, updates=max(1, round(p.updates * updates_scale))
        )
        if p.n_envs % p.minibatches:
            p = dataclasses.replace(p, minibatches=1)
        phases.append((ph.get("name", f"phase{len(phases) + 1}"), p))
    (out / "config.json").write_text(
        json.dumps(
            {
                **{k: v for k, v in cfg.items() if not k.startswith("_")},
                "overrides": overrides,
                "effective_phases": [{"name": n, **dataclasses.asdict(p)} for n, p in phases],
            },
            indent=2,
        )
    )

    init_params = None
    init_note = None
    if cfg["init_checkpoint"]:  # a trained policy, e.g. the protocol-v1 checkpoint to fine-tune
        ckpt = Path(cfg["init_checkpoint"])
        if not ckpt.is_absolute():
            here = Path(cfg["_path"]).parent / ckpt
            ckpt = here if here.is_file() else CHECKPOINT_DIR / ckpt
        _, init_params, _ = read_policy(ckpt)
        init_note = str(ckpt)
        log(f"{name}: starting from {ckpt}")
    elif cfg["init_from"]:
        kw = {"resume": resume, "n_envs": n_envs, "updates_scale": updates_scale,
              "max_minutes": max_minutes, "progress": progress, "log": log, "seed": seed,
              "devices": devices}  # fmt: skip
        ckpt = _resolve_init(cfg, out_root, kw)
        _, init_params, _ = read_policy(ckpt)
        init_note = str(ckpt)
        log(f"{name}: starting from {ckpt}")

    t_setup = time.perf_counter()
    env, pool = training_pool(cfg)
    opp_spec, opp_params = make_opponent(cfg["opponent"])
    policy_cfg = PolicyConfig.from_dict(cfg["policy"])
    algo = PPO(env.bank, pool, policy_cfg, opp_spec, opp_params, devices=devices,
               env_config=env.config)  # fmt: skip
    key = jax.random.key(int(cfg["seed"]))
    rs = algo.init(key, phases[0][1], params=init_params)
    if init_params is not None:  # checkpoint params are plain dicts: match the module's structure
        rs = rs.replace(params=serialization.from_state_dict(rs.params, init_params))

    state_path, csv_path = out / "state.msgpack", out / "curve.csv"
    prog = {"phase": 0, "update": 0, "total_update": 0, "env_steps": 0, "wall_s": 0.0}
    rows: list[dict[str, Any]] = []
    if resume and state_path.is_file():
        rs, prog = load_state(state_path, rs)
        rows = [r for r in _read_csv(csv_path) if int(r["total_update"]) <= prog["total_update"]]
        log(f"{name}: resuming at phase {prog['phase'] + 1}, update {prog['update']}")
        if prog["phase"] < len(phases):
            rs = algo.reset_envs(rs, phases[prog["phase"]][1], jax.random.fold_in(rs.key, 7))
    elif not resume:
        state_path.unlink(missing_ok=True)
    log(f"{name}: setup {time.perf_counter() - t_setup:.1f} s (pool {cfg['pool_size']} episodes)")

    from models.ppo import set_lr

    t0 = time.perf_counter() - prog["wall_s"]
    total = sum(p.updates for _, p in phases)
    cut: dict[str, int] = dict(prog.get("cut", {}))
    # Time budget per phase, in proportion to its configured updates (the whole run's budget).
    budget = [
        (max_minutes * 60 * p.updates / total if max_minutes else float("inf")) for _, p in phases
    ]
    bar = _progress(progress)
    with bar:
        task = bar.add_task(name, total=total, completed=prog["total_update"], info="")
        for pi in range(prog["phase"], len(phases)):
            pname, ppo = phases[pi]
            t_phase = time.perf_counter() - prog.get("phase_wall_s", 0.0)
            if prog["update"] == 0:
                rs = rs.replace(opt_state=set_lr(rs.opt_state, ppo.lr))
                if pi > 0 and phases[pi - 1][1].n_envs != ppo.n_envs:
                    rs = algo.reset_envs(rs, ppo, jax.random.fold_in(rs.key, pi))
            for u in range(prog["update"], ppo.updates):
                rs, m = algo.update(rs, ppo)
                m = metrics_to_host(m)
                prog["update"], prog["total_update"] = u + 1, prog["total_update"] + 1
                prog["env_steps"] += ppo.n_envs * ppo.n_steps
                prog["wall_s"] = time.perf_counter() - t0
                rows.append({**m, "phase": pname, "update": u + 1, "lambda_e": ppo.lambda_e,
                             "lr": ppo.lr, **{k: prog[k] for k in
                                              ("total_update", "env_steps", "wall_s")}})  # fmt: skip
                bar.update(task, advance=1, info=(f"{pname} R {m['return']:6.1f} SR "
                           f"{m['success']:.2f} HN {m['hn']:.2f} unn {m['unnecessary_goals']:.2f}"))  # fmt: skip
                prog["phase_wall_s"] = time.perf_counter() - t_phase
                over = prog["phase_wall_s"] > budget[pi] and u + 1 < ppo.updates
                if over:
                    cut[pname] = u + 1
                    prog["cut"] = cut
                    log(f"{name}: {pname} stopped by the time limit after {u + 1} updates")
                    bar.update(task, advance=ppo.updates - u - 1)
                last = u + 1 == ppo.updates or over
                if (u + 1) % int(cfg["checkpoint_every"]) == 0 or last:
                    if last:
                        prog["phase"], prog["update"], prog["phase_wall_s"] = pi + 1, 0, 0.0
                    save_state(state_path, rs, prog)
                    _write_csv(csv_path, rows)
                if over:
                    break
            prog["phase"], prog["update"], prog["phase_wall_s"] = pi + 1, 0, 0.0
    _write_csv(csv_path, rows)
    plot_curve(csv_path, out / "curve.png", title=name)
    meta = {
        "env_steps": prog["env_steps"],
        "updates": prog["total_update"],
        "train_wall_s": round(prog["wall_s"], 1),
        "init_from": init_note,
        "overrides": overrides,
        "phases_cut_by_time_limit": cut,
        "opponent_sha256": _opponent_hash(cfg["opponent"]),
        "device": str(jax.devices()[0].device_kind),
        "final": rows[-1] if rows else None,
    }
    ckpt = save_policy(out / f"policy_{name}.msgpack", cfg, rs.params, meta)
    if checkpoint is not None:
        dst = Path(checkpoint)
        if dst.is_dir() or str(checkpoint).endswith(os.sep):
            dst = dst / ckpt.name
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_bytes(ckpt.read_bytes())
    log(f"{name}: {prog['total_update']} updates, {prog['env_steps']:,} env steps in "
        f"{prog['wall_s']:.0f} s -> {ckpt}")  # fmt: skip
    return ckpt


def _opponent_hash(spec: dict | None) -> str | None:
    """sha256 of the opponent checkpoint a config uses (the policy depends on its features)."""
    if spec is None or "init" in spec:
        return None
    import hashlib

    from models.checkpoint import resolve_opponent

    path = resolve_opponent(spec.get("checkpoint"))
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def _progress(enabled: bool):
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TimeElapsedColumn(), TimeRemainingColumn(), TextColumn("{task.fields[info]}"),
        console=Console(stderr=True), disable=not enabled,
    )  # fmt: skip
