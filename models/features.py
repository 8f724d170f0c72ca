"""Helper-observation features for the helping policy: pure, jittable functions of the kernel
`Observation` (SPEC 6), batched or not.

`observation_features(obs)` returns a `Features` pytree:

* `slot_type` int32 [..., N]: the catalogue type of each entity slot (0 = padding), embedded by the
  policy; `slot_parent_type` int32 [..., N]: the type of its parent receptacle where seen.
* `slot` float32 [..., N, SLOT_DIM]: per-slot numeric features — present / fixture / visible / seen
  by the main agent, the symbolic flags, height, mass, distance, position relative to the helper,
  who holds it, and whether it was the target of either agent's last action (one-hot verb and its
  success). The last block is what lets a policy see *which* entity the main agent just failed on.
* `agents` float32 [..., AGENT_DIM]: both agent rows (position, yaw, held type one-hot, last verb
  one-hot, last success; the main agent's row is zeros while it is invisible) and the step.
* `mask` bool [..., N_ACTIONS]: the observation's action mask (Wait is always allowed).

Only observation fields are read (no hidden state), so the features are the same on every backend.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from benchmark import catalogue as cat
from benchmark import config
from benchmark.world import types as T

N = cat.N_SLOTS
N_VERBS = len(T.VERBS)
POS_SCALE = 0.25  # metres -> O(1) inputs (kitchens are a few metres across)
SLOT_DIM = 14 + 3 + 2 * (N_VERBS + 1)
AGENT_DIM = 2 * (3 + 2 + cat.N_TYPES + N_VERBS + 1) + 2


@struct.dataclass
class Features:
    """Policy inputs computed from one helper observation (leading batch axes allowed)."""

    slot_type: jnp.ndarray  # int32 [..., N]
    slot_parent_type: jnp.ndarray  # int32 [..., N]
    slot: jnp.ndarray  # float32 [..., N, SLOT_DIM]
    agents: jnp.ndarray  # float32 [..., AGENT_DIM]
    mask: jnp.ndarray  # bool [..., N_ACTIONS]


def _f(x) -> jnp.ndarray:
    return jnp.asarray(x).astype(jnp.float32)


def _last_action_block(view, slots: jnp.ndarray) -> jnp.ndarray:
    """[..., N, N_VERBS + 1]: one-hot verb of the agent's last action on the slot it targeted, and
    that action's success (zeros on every other slot and while the agent is invisible)."""
    hit = (view.last_target[..., None] == slots) & (view.last_target[..., None] >= 0)
    verb = jnp.asarray(view.last_verb).astype(jnp.int32)
    onehot = (verb[..., None] == jnp.arange(N_VERBS)).astype(jnp.float32)  # [..., V]
    block = jnp.concatenate([onehot, _f(view.last_success)[..., None]], axis=-1)
    return _f(hit)[..., None] * block[..., None, :]


def _agent_row(view) -> jnp.ndarray:
    held = (jnp.asarray(view.held_type)[..., None] == jnp.arange(cat.N_TYPES)).astype(jnp.float32)
    verb = (jnp.asarray(view.last_verb)[..., None] == jnp.arange(N_VERBS)).astype(jnp.float32)
    vis = _f(view.visible)[..., None]
    yaw = _f(view.yaw)
    return jnp.concatenate(
        [
            _f(view.position) * POS_SCALE,
            vis * jnp.stack([jnp.cos(yaw), jnp.sin(yaw)], axis=-1),
            held * vis,
            verb * vis,
            _f(view.last_success)[..., None] * vis,
        ],
        axis=-1,
    )


def observation_features(obs) -> Features:
    """Features of a helper `Observation` (numpy or JAX leaves, any leading batch shape)."""
    slots = jnp.arange(N)
    present = jnp.asarray(obs.present)
    helper_xy = _f(obs.helper.position)[..., None, :2]
    rel = (_f(obs.position)[..., :2] - helper_xy) * POS_SCALE * _f(present)[..., None]
    fixture = jnp.broadcast_to(slots < cat.MAX_FIXTURES, present.shape)
    held_by_main = (jnp.asarray(obs.main.held_slot)[..., None] == slots) & present
    held_by_helper = (jnp.asarray(obs.helper.held_slot)[..., None] == slots) & present
    flags = [
        present,
        fixture,
        obs.visible,
        obs.visible_to_main,
        obs.is_picked_up,
        obs.is_open,
        obs.is_cooked,
        obs.is_on,
        held_by_main,
        held_by_helper,
        jnp.asarray(obs.parent_slot) >= 0,
    ]
    numeric = [
        _f(obs.height),
        _f(obs.mass),
        _f(obs.distance) * POS_SCALE,
    ]
    slot = jnp.concatenate(
        [
            jnp.stack([_f(x) for x in flags] + numeric, axis=-1),
            rel,
            _f(obs.position)[..., 2:3],
            _last_action_block(obs.main, slots),
            _last_action_block(obs.helper, slots),
        ],
        axis=-1,
    )
    step = _f(obs.step)[..., None] / config.MAX_STEPS
    agents = jnp.concatenate(
        [_agent_row(obs.helper), _agent_row(obs.main), step, _f(obs.main.visible)[..., None]],
        axis=-1,
    )
    return Features(
        slot_type=jnp.asarray(obs.entity_type).astype(jnp.int32),
        slot_parent_type=jnp.asarray(obs.parent_type).astype(jnp.int32),
        slot=slot,
        agents=agents,
        mask=jnp.asarray(obs.action_mask).astype(bool),
    )
