"""A pool of pre-sampled episodes that a jitted environment draws from with a key.

Episodes are sampled on the host (numpy: `benchmark.world.episodes`), so a jitted `reset(key)`
cannot sample a fresh one; instead a pool of them is stacked once into device arrays and `reset`
draws an index from its key. This is the drawing that gymnax/JaxMARL-style environments need
(`benchmark.interop.gymnax_env`, `benchmark.interop.jaxmarl_env`); PPO-style trainers can use it
for auto-reset too.

    pool = EpisodePool.training(env, size=256, seed=0)   # training sampler on env's kitchens
    pool = EpisodePool.of(env, manifest_episodes)         # or any episodes, e.g. a manifest's
    ep = pool.draw(key)                                   # inside jit: one EpisodeArrays
    state = benchmark.world.env.reset(env.bank, env.config, key, ep)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from benchmark.world.episodes import Episode, sample_training_episode
from benchmark.world.state import EpisodeArrays

_POOL_TAG = 0x5F00_1


def pool_seeds(seed: int, n: int, tag: int = _POOL_TAG) -> np.ndarray:
    """`n` distinct-looking episode seeds (non-negative int64) derived from one `seed` (`tag`
    keeps the pools of different users apart: PPO's training pool has its own)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    ss = np.random.SeedSequence([int(tag), int(seed)])
    return (ss.generate_state(n, np.uint64) >> np.uint64(33)).astype(np.int64)


def training_episodes(kitchens: Sequence[Any], size: int, seed: int, protocol: int = 1):
    """`size` training episodes (`sample_training_episode`): episode j on kitchen j mod K."""
    if isinstance(size, bool) or not isinstance(size, int | np.integer) or size < 1:
        raise ValueError(f"pool size must be an integer >= 1, got {size!r}")
    if not kitchens:
        raise ValueError("no kitchens to sample training episodes on")
    seeds = pool_seeds(seed, int(size))
    return [
        sample_training_episode(kitchens[j % len(kitchens)], int(s), protocol=protocol)
        for j, s in enumerate(seeds)
    ]


@struct.dataclass
class EpisodePool:
    """Episodes stacked along a leading axis (`EpisodeArrays` of shape [size, ...])."""

    episodes: EpisodeArrays

    @classmethod
    def of(cls, env: Any, episodes: Sequence[Episode]) -> EpisodePool:
        """A pool of the given episodes, as arrays of `env`'s kitchen bank (`env.episode`)."""
        episodes = list(episodes)
        if not episodes:
            raise ValueError("an episode pool needs at least one episode")
        return cls(env.episode(episodes))

    @classmethod
    def training(cls, env: Any, size: int, seed: int = 0, protocol: int = 1) -> EpisodePool:
        """`size` training episodes on `env`'s kitchens (`training_episodes`)."""
        return cls.of(env, training_episodes(env.kitchens, size, seed, protocol))

    @property
    def size(self) -> int:
        return int(self.episodes.row.shape[0])

    def take(self, index) -> EpisodeArrays:
        """Episode `index` (an int or a traced int32; jit-safe)."""
        return jax.tree_util.tree_map(lambda x: x[index], self.episodes)

    def draw(self, key: jax.Array) -> EpisodeArrays:
        """An episode drawn uniformly with `key` (jit/vmap-safe)."""
        return self.take(jax.random.randint(key, (), 0, self.size))

    def index(self, key: jax.Array) -> jnp.ndarray:
        """The index `draw(key)` takes."""
        return jax.random.randint(key, (), 0, self.size)
