"""The Smart Help task as a `dm_control.composer.Task`, so `composer.Environment(task)` is a
`dm_env.Environment` on the physical kitchen.

The action is the helper's intentional action index; one environment step is one intentional step:
`before_step` runs the main agent's and the helper's sub-actions through `PhysicsEnv` (the planner
simulates their substeps on the composer physics), then composer advances one more substep. The
observation is the helper observation of SPEC 6 (the kernel's arrays, flattened as in
`benchmark.dmenv.flatten_observation`) exposed as composer observables; reward, termination and
discount follow SPEC 7 (discount 0 when the task is done, 1 when the step limit truncates).

    task = SmartHelpTask(make_episode(load_kitchen(20), "MakeBreakfast", "height", seed=0))
    env = composer.Environment(task, strip_singleton_obs_buffer_dim=True)
    timestep = env.reset(); timestep = env.step(0)
"""

from __future__ import annotations

import jax
import numpy as np
from dm_control import composer
from dm_control.composer.observation import observable
from dm_env import specs

from benchmark.dmenv import flatten_observation
from benchmark.physics import params as P
from benchmark.physics.arena import KitchenArena, scene_from_physics
from benchmark.physics.planner import Planner
from benchmark.world import types as T
from benchmark.world.episodes import Episode
from benchmark.world.public import to_numpy


class SmartHelpTask(composer.Task):
    """One Smart Help episode (its kitchen, task and the main agent's capability) on physics."""

    def __init__(self, episode: Episode, lambda_e: float = 1.0):
        from benchmark.physics.env import PhysicsEnv

        self.episode = episode
        self._env = PhysicsEnv([episode.kitchen_id], lambda_e=lambda_e)
        self._arena = KitchenArena(self._env.kitchen(episode.kitchen_id))
        self._arrays = self._env.episode(episode)
        self._state = None
        self._flat: dict[str, np.ndarray] = {}
        self.set_timesteps(control_timestep=P.TIMESTEP, physics_timestep=P.TIMESTEP)
        # Observables are read from the latest state; their shapes come from a first reset on the
        # environment's own scene (composer compiles its own physics later).
        first = self._env.reset(jax.random.key(0), self._arrays)
        self._flat = flatten_observation(to_numpy(first.obs))
        self._observables = {
            name: observable.Generic(lambda physics, n=name: self._flat[n]) for name in self._flat
        }
        for obs in self._observables.values():
            obs.enabled = True

    @property
    def root_entity(self) -> KitchenArena:
        return self._arena

    @property
    def task_observables(self):
        return self._observables

    @property
    def state(self):
        """The full state (hidden information: oracle agents and debugging only)."""
        return self._state

    def action_spec(self, physics):
        return specs.DiscreteArray(T.N_ACTIONS, name="action")

    def after_compile(self, physics, random_state) -> None:
        scene = scene_from_physics(self._arena, physics)
        self._env._scenes[self.episode.kitchen_id] = (scene, Planner(scene))
        self._env._latest.clear()

    def initialize_episode(self, physics, random_state) -> None:
        self._state = self._env.reset(jax.random.key(0), self._arrays)
        self._flat.update(flatten_observation(to_numpy(self._state.obs)))

    def before_step(self, physics, action, random_state) -> None:
        action = int(np.asarray(action))
        T.decode_action(action)  # a clear error outside the table
        self._state = self._env.step(self._state, action)
        self._flat.update(flatten_observation(to_numpy(self._state.obs)))

    def get_reward(self, physics) -> float:
        return float(self._state.reward)

    def should_terminate_episode(self, physics) -> bool:
        return bool(self._state.terminated) or bool(self._state.truncated)

    def get_discount(self, physics) -> float:
        return 0.0 if bool(self._state.terminated) else 1.0
