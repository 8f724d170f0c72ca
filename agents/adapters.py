"""Adapters from batched JAX policies (what training produces) to the per-episode Helper protocol.

A trained policy is usually a pure function over a batch of observations,

    fn(params, obs_batch, key) -> actions        # obs_batch: Observation with a leading batch axis

`JaxPolicyAdapter` jits it once (per policy function, shared by every adapter of it), feeds it one observation at a time with a batch axis of 1, and
draws a fresh PRNG key per step from an episode key derived, at every `reset`, from
(constructor `seed`, `episode_info.kitchen_id`, `episode_seed`) exactly as the `random` baseline
does (the runner sets `agent.episode_seed` before `reset`), so runs are reproducible whatever the
episode order or process.

Example (a tiny policy: uniform over the action mask, with a learned bias per action):

    import jax, jax.numpy as jnp
    from agents.adapters import JaxPolicyAdapter
    from benchmark.world.types import N_ACTIONS

    def masked_bias_policy(params, obs, key):
        logits = jnp.where(obs.action_mask, params["bias"], -jnp.inf)   # [B, N_ACTIONS]
        return jax.random.categorical(key, logits)                      # [B]

    params = {"bias": jnp.zeros(N_ACTIONS)}
    agent = JaxPolicyAdapter(masked_bias_policy, params, seed=0)

To make it loadable with `--agent my_file.py:MyAgent`, subclass it with a no-argument constructor
that loads the parameters.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from agents.base import Helper
from agents.baselines import check_seed, episode_rng
from benchmark.world import types as T
from benchmark.world.public import EpisodeInfo

Policy = Callable[[Any, Any, jax.Array], Any]
# policy fn -> its jitted step (kept for the process: the few policies a run uses compile once)
_STEPS: dict[Any, Callable[..., Any]] = {}


def _jitted_step(fn: Policy) -> Callable[[Any, Any, jax.Array], tuple[jax.Array, jax.Array]]:
    """jit((params, obs, key) -> (action, next key)) around `fn`, built once per policy function."""
    try:
        return _STEPS[fn]
    except (KeyError, TypeError):
        pass

    def step(params: Any, obs: Any, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        key, sub = jax.random.split(key)
        batch = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], obs)
        actions = jnp.asarray(fn(params, batch, sub))
        return actions.reshape(-1)[0].astype(jnp.int32), key

    jitted = jax.jit(step)
    with contextlib.suppress(TypeError):  # an unhashable callable: not shared across instances
        _STEPS[fn] = jitted
    return jitted


class JaxPolicyAdapter(Helper):
    """A batched JAX policy `fn(params, obs_batch, key) -> actions` as a per-episode helper."""

    name = "jax_policy"

    def __init__(self, fn: Policy, params: Any = None, seed: int = 0, name: str | None = None):
        if not callable(fn):
            raise TypeError(f"fn must be callable (params, obs_batch, key) -> actions, got {fn!r}")
        self.fn, self.params = fn, params
        self.seed = check_seed(seed, "seed")
        self.episode_seed = 0  # set by the runner before each reset
        if name is not None:
            self.name = name  # type: ignore[misc]
        self._key = jax.random.key(0)

        self._step = _jitted_step(fn)

    def reset(self, episode_info: EpisodeInfo) -> None:
        self.episode_info = episode_info
        rng = episode_rng(self.seed, episode_info.kitchen_id, self.episode_seed)
        self._key = jax.random.key(int(rng.integers(2**31)))

    def act(self, observation: Any) -> int:
        action, self._key = self._step(self.params, observation, self._key)
        a = int(np.asarray(action))
        if not 0 <= a < T.N_ACTIONS:
            raise ValueError(
                f"policy returned action {a}, outside the action table 0..{T.N_ACTIONS - 1}"
            )
        return a
