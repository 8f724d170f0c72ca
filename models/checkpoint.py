"""Checkpoints of the learned models: reading, writing and parameter conversion (SPEC 10).

The one place that knows the file formats, so that inference (`agents.learned`, the `om` goal
predictor) needs only this module and `models.networks`, never a trainer:

* opponent model (`smart-help-opponent-model` v1, e.g. the committed
  `models/checkpoints/opponent_v1.msgpack`): `save_opponent`, `read_opponent`, `load_opponent`;
* helping policy (`smart-help-policy` v1, `models/checkpoints/policy_<name>.msgpack`, written by
  `benchmark train policy`): `save_policy`, `read_policy`;
* `make_opponent(entry)`: the frozen opponent model a policy config's `opponent` entry names.

Both formats are msgpack (flax.serialization) with the config and metadata as JSON strings and
the parameters stored as float16. Loading converts them to float32 in numpy and moves the whole tree
to the device in one `device_put`: converting leaf by leaf with `jnp.asarray` costs one tiny
compiled XLA op per distinct shape (~110 compiles for a policy), which dominated a cold start.
float16 -> float32 is exact, so the parameters are the same either way.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

from models.networks import OpponentSpec
from models.opponent import OpponentConfig, OpponentModel, init_params

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
DEFAULT_CHECKPOINT = CHECKPOINT_DIR / "opponent_v1.msgpack"  # the committed opponent model
OPPONENT_FORMAT, OPPONENT_VERSION = "smart-help-opponent-model", 1
POLICY_FORMAT, POLICY_VERSION = "smart-help-policy", 1
_RETRAIN = "retrain with `benchmark train opponent` (see docs/opponent.md)"


class ConfigError(ValueError):
    """A policy training config or policy checkpoint that cannot be used (one-line message)."""


def to_float32(tree: Any) -> Any:
    """Every leaf as a float32 numpy array (host-side; no XLA op is compiled)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x, np.float32), tree)


def _write(path: Path, fmt: str, version: int, config: str, meta: dict | None, params: Any) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    half = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float16), jax.device_get(params))
    blob = {
        "format": fmt,
        "version": version,
        "config": config,
        "meta": json.dumps(meta or {}, sort_keys=True),
        "params": serialization.to_state_dict(half),
    }
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(serialization.msgpack_serialize(blob))
    tmp.replace(path)
    return path


# --------------------------------------------------------------------------- opponent model


def save_opponent(
    path: str | Path, cfg: OpponentConfig, params: Any, meta: dict | None = None
) -> Path:
    """Write an inference checkpoint: the config, metadata and the parameters stored as float16
    (halves the file; the accuracy change is below 1e-3)."""
    config = json.dumps(dataclasses.asdict(cfg), sort_keys=True)
    return _write(Path(path), OPPONENT_FORMAT, OPPONENT_VERSION, config, meta, params)


def resolve_opponent(path: str | Path | None) -> Path:
    """An opponent checkpoint's path: None = the committed default; a bare file name that is not
    a file here names a committed checkpoint (`models/checkpoints/<name>`)."""
    if path is None:
        return DEFAULT_CHECKPOINT
    p = Path(path)
    if not p.is_file() and p.parent == Path(".") and (CHECKPOINT_DIR / p).is_file():
        return CHECKPOINT_DIR / p
    return p


def read_opponent(path: str | Path | None = None) -> tuple[OpponentConfig, Any, dict]:
    """(config, float32 params, metadata) of an opponent checkpoint (None = the committed one); a
    missing or corrupt file is a one-line ValueError naming the path and how to retrain. A file
    is read once per process (the learned helper and its `om` beliefs share one copy)."""
    path = resolve_opponent(path)
    if not path.is_file():
        raise ValueError(f"opponent model checkpoint {path} not found; {_RETRAIN}")
    st = path.stat()
    cfg, params, meta = _read_opponent(str(path.resolve()), st.st_size, st.st_mtime_ns)
    return cfg, params, dict(meta)


@functools.lru_cache(maxsize=8)
def _read_opponent(path_str: str, size: int, mtime_ns: int) -> tuple[OpponentConfig, Any, dict]:
    del size, mtime_ns  # part of the cache key: a rewritten file is read again
    path = Path(path_str)
    try:
        blob = serialization.msgpack_restore(path.read_bytes())
        if not isinstance(blob, dict) or blob.get("format") != OPPONENT_FORMAT:
            raise ValueError("not an opponent model checkpoint")
        if blob.get("version") != OPPONENT_VERSION:
            raise ValueError(
                f"checkpoint version {blob.get('version')}, expected {OPPONENT_VERSION}"
            )
        cfg = OpponentConfig.from_dict(json.loads(blob["config"]))
        meta = json.loads(blob.get("meta", "{}"))
        template = jax.eval_shape(lambda: init_params(OpponentModel(cfg)))
        params = serialization.from_state_dict(template, blob["params"])
        shapes_ok = jax.tree_util.tree_all(
            jax.tree_util.tree_map(
                lambda t, p: tuple(t.shape) == tuple(np.shape(p)), template, params
            )
        )
        if not shapes_ok:
            raise ValueError("parameter shapes do not match the model config")
        params = jax.device_put(to_float32(params))
    except ValueError as e:
        raise ValueError(
            f"opponent model checkpoint {path} is unreadable ({e}); {_RETRAIN}"
        ) from None
    except Exception as e:  # msgpack/flax errors of a truncated or foreign file
        raise ValueError(
            f"opponent model checkpoint {path} is corrupt ({type(e).__name__}); {_RETRAIN}"
        ) from None
    return cfg, params, meta


def load_opponent(path: str | Path | None = None) -> tuple[OpponentModel, Any]:
    """(model, params) from a checkpoint; None = the committed default `opponent_v1.msgpack`."""
    cfg, params, _ = read_opponent(path)
    return OpponentModel(cfg), params


def make_opponent(entry: dict | None) -> tuple[OpponentSpec | None, Any]:
    """The frozen opponent model described by a policy config's `opponent` entry.

    `{"checkpoint": null}` loads the committed model; `{"init": {"seed": 0, "config": {...}}}`
    builds a randomly initialised one (tests and CPU smoke runs only, before a checkpoint exists).
    """
    if entry is None:
        return None, None
    if "init" in entry:
        init = entry["init"]
        model = OpponentModel(OpponentConfig.from_dict(init.get("config", {})))
        params = init_params(model, int(init.get("seed", 0)))
    else:
        model, params = load_opponent(entry.get("checkpoint"))
    spec = OpponentSpec(
        model=model,
        use_goal=bool(entry.get("use_goal", True)),
        use_capability=bool(entry.get("use_capability", True)),
    )
    return spec, params


# --------------------------------------------------------------------------- helping policy


def save_policy(path: str | Path, cfg: dict, params: Any, meta: dict | None = None) -> Path:
    """The inference checkpoint: float16 parameters, the config (private `_` keys dropped) and
    metadata."""
    public = {k: v for k, v in cfg.items() if not k.startswith("_")}
    config = json.dumps(public, sort_keys=True)
    return _write(Path(path), POLICY_FORMAT, POLICY_VERSION, config, meta, params)


def read_policy(path: str | Path) -> tuple[dict, Any, dict]:
    """(config, float32 params as nested dicts of arrays, metadata) of an inference checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"policy checkpoint {path} not found; train it with `benchmark train "
                          "policy --config models/configs/policy/<name>.json`")  # fmt: skip
    try:
        blob = serialization.msgpack_restore(path.read_bytes())
        if blob.get("format") != POLICY_FORMAT or blob.get("version") != POLICY_VERSION:
            raise ValueError("not a policy checkpoint of this version")
        params = jax.device_put(to_float32(blob["params"]))
        return json.loads(blob["config"]), params, json.loads(blob.get("meta", "{}"))
    except ValueError as e:
        raise ConfigError(f"policy checkpoint {path} is unreadable ({e})") from None
    except Exception as e:
        raise ConfigError(f"policy checkpoint {path} is corrupt ({type(e).__name__})") from None
