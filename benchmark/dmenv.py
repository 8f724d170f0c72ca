"""`make_env`: one Smart Help episode as a `dm_env.Environment` (the kernel or physics backend).

The observation is the helper observation of SPEC 6 as a flat dict of numpy arrays (nested agent rows
become keys like ``"main.position"``), the action is an index into the intentional action table.
Terminated episodes end with discount 0, truncated ones (step limit) with discount 1, so the two stay
distinct; `timestep.last()` holds for both and `env.truncated` says which.
"""

from __future__ import annotations

from typing import Any

import dm_env
import jax
import numpy as np
from dm_env import specs

from benchmark.world import types as T
from benchmark.world.episodes import Episode, make_episode
from benchmark.world.public import EpisodeInfo, HiddenInfo, to_numpy

BACKENDS = ("kernel", "physics")


def _backend_env(backend: str, kitchen_id: int, lambda_e: float):
    if backend == "physics":
        from benchmark.physics.env import PhysicsEnv

        return PhysicsEnv([kitchen_id], lambda_e=lambda_e)
    from benchmark.world.env import SmartHelpEnv

    return SmartHelpEnv([kitchen_id], lambda_e=lambda_e)


def flatten_observation(obs: Any) -> dict[str, np.ndarray]:
    """The Observation pytree as {'field': array, 'helper.position': array, ...}."""
    out: dict[str, np.ndarray] = {}
    for name, value in vars(obs).items():
        if hasattr(value, "__dataclass_fields__"):
            for sub, v in vars(value).items():
                out[f"{name}.{sub}"] = np.asarray(v)
        else:
            out[name] = np.asarray(value)
    return out


class SmartHelpDmEnv(dm_env.Environment):
    """A dm_env over one fixed episode; `reset()` restarts it."""

    def __init__(self, episode: Episode, backend: str = "kernel", lambda_e: float = 1.0):
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; available: {', '.join(BACKENDS)}")
        self.episode = episode
        self.backend = backend
        self._env = _backend_env(backend, episode.kitchen_id, lambda_e)
        self._arrays = self._env.episode(episode)
        self.kitchen = self._env.kitchen(episode.kitchen_id)
        self.episode_info = EpisodeInfo.from_kitchen(self.kitchen)
        self._state = None
        self.truncated = False
        first = self._env.reset(jax.random.key(0), self._arrays)
        self._spec = {
            k: specs.Array(v.shape, v.dtype, name=k)
            for k, v in flatten_observation(to_numpy(first.obs)).items()
        }

    def hidden_info(self) -> HiddenInfo:
        """Goals, necessity and capability: for oracle agents only."""
        return HiddenInfo.from_episode(self.episode, self.kitchen)

    @property
    def state(self):
        """The full state (hidden information: oracle agents and debugging only)."""
        return self._state

    def reset(self) -> dm_env.TimeStep:
        self._state = self._env.reset(jax.random.key(0), self._arrays)
        self.truncated = False
        return dm_env.restart(flatten_observation(to_numpy(self._state.obs)))

    def step(self, action) -> dm_env.TimeStep:
        if self._state is None or bool(self._state.terminated) or bool(self._state.truncated):
            return self.reset()
        action = int(action)
        T.decode_action(action)  # clear error for an index outside the table
        self._state = self._env.step(self._state, action)
        obs = flatten_observation(to_numpy(self._state.obs))
        reward = float(self._state.reward)
        if bool(self._state.terminated):
            return dm_env.termination(reward, obs)
        if bool(self._state.truncated):
            self.truncated = True
            return dm_env.truncation(reward, obs)
        return dm_env.transition(reward, obs)

    def observation_spec(self):
        return self._spec

    def action_spec(self):
        return specs.DiscreteArray(T.N_ACTIONS, name="action")

    def reward_spec(self):
        return specs.Array((), np.float64, name="reward")


def make_env(
    kitchen: int,
    task: str,
    capability: str | np.ndarray,
    seed: int = 0,
    backend: str = "kernel",
    lambda_e: float = 1.0,
) -> SmartHelpDmEnv:
    """A dm_env of the episode sampled from (kitchen, task, capability, seed)."""
    from benchmark.kitchens import load_kitchen

    return SmartHelpDmEnv(
        make_episode(load_kitchen(kitchen), task, capability, seed), backend, lambda_e
    )
