"""Property tests of the kernel under random helpers: conservation, no NaNs, determinism."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from toy_kitchen import toy_kitchen

from benchmark import catalogue as cat
from benchmark import config
from benchmark.world import types as T
from benchmark.world.env import SmartHelpEnv, reset, step
from benchmark.world.episodes import make_episode

K = toy_kitchen()
ENV = SmartHelpEnv([K])
F = cat.MAX_FIXTURES


@functools.partial(jax.jit, static_argnums=())
def trajectory(bank, ep, actions):
    s0 = reset(bank, ENV.config, jax.random.key(0), ep)

    def body(s, a):
        s = step(bank, ENV.config, s, a)
        return s, s

    return jax.lax.scan(body, s0, actions)[1]


def check_world(traj, n_spots_of):
    parent, spot, holder = (
        np.asarray(x) for x in (traj.world.parent, traj.world.spot, traj.world.holder)
    )
    held = np.asarray(traj.world.held)
    etype = np.asarray(traj.episode.entity_type)[0]
    objects = [s for s in range(F, cat.N_SLOTS) if etype[s]]
    for t in range(parent.shape[0]):
        places = set()
        for o in objects:
            in_hand = holder[t, o] > 0
            on_spot = parent[t, o] >= 0
            assert in_hand != on_spot, f"object {o} is in {int(in_hand) + int(on_spot)} places"
            if in_hand:
                assert held[t, holder[t, o] - 1] == o and parent[t, o] == -1
            else:
                assert 0 <= spot[t, o] < n_spots_of(parent[t, o]), (o, parent[t, o], spot[t, o])
                assert (parent[t, o], spot[t, o]) not in places, "two objects share a spot"
                places.add((parent[t, o], spot[t, o]))
        for agent in range(2):
            if held[t, agent] >= 0:
                assert holder[t, held[t, agent]] == agent + 1
        assert holder[t, :F].sum() == 0 and (parent[t, :F] == -1).all()


def n_spots_of(r):
    if r < F:
        return int(K.n_spots[r])
    return len(cat.OBJECT_SPOT_OFFSETS[cat.TYPE_NAMES[K.entity_type[r]]])


def obs_floats(obs):
    return [x for x in jax.tree_util.tree_leaves(obs) if jnp.issubdtype(x.dtype, jnp.floating)]


# Random actions mostly hit present slots and useful verbs, so the world actually changes.
present = [s for s in range(cat.N_SLOTS) if K.entity_type[s]]
action_st = st.one_of(
    st.integers(0, T.N_ACTIONS - 1),
    st.builds(lambda v, t: T.action_index(v, t), st.integers(1, 6), st.sampled_from(present)),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    task=st.sampled_from(config.TASKS),
    ctype=st.sampled_from(config.CAPABILITY_TYPES),
    seed=st.integers(0, 10_000),
    actions=st.lists(action_st, min_size=config.MAX_STEPS, max_size=config.MAX_STEPS),
)
def test_conservation_and_no_nans_under_random_helpers(task, ctype, seed, actions):
    ep = ENV.episode(make_episode(K, task, ctype, seed))
    traj = trajectory(ENV.bank, ep, jnp.asarray(actions, jnp.int32))
    check_world(traj, n_spots_of)
    for x in obs_floats(traj.obs):
        assert np.isfinite(np.asarray(x)).all()
    assert np.isfinite(np.asarray(traj.reward)).all()
    # terminated and truncated never both; once ended, the episode stays ended.
    term, trunc = np.asarray(traj.terminated), np.asarray(traj.truncated)
    assert not (term & trunc).any()
    ended = term | trunc
    assert (np.maximum.accumulate(ended) == ended).all()
    # Progress bookkeeping stays within range.
    ptr = np.asarray(traj.world.pointer)
    assert (ptr >= 0).all() and (ptr <= np.asarray(traj.episode.n_goals)).all()


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), actions=st.lists(action_st, min_size=30, max_size=30))
def test_same_episode_same_trajectory(seed, actions):
    ep = make_episode(K, "ArrangeRoom", "weight", seed)
    again = make_episode(K, "ArrangeRoom", "weight", seed)
    assert ep.key() == again.key()
    a = jnp.asarray(actions, jnp.int32)
    t1 = trajectory(ENV.bank, ENV.episode(ep), a)
    t2 = trajectory(ENV.bank, ENV.episode(again), a)
    for x, y in zip(jax.tree_util.tree_leaves(t1), jax.tree_util.tree_leaves(t2), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_auto_reset_restarts_ended_episodes():
    env = SmartHelpEnv([K], auto_reset=True)
    ep = make_episode(K, "MakeCoffee", "full", 0)  # the main agent finishes alone
    s = env.reset(jax.random.key(0), ep)
    plain = ENV.reset(jax.random.key(0), ep)
    lengths = []
    for _ in range(2):
        n = 0
        while True:
            s = env.step(s, 0)
            n += 1
            if bool(s.terminated) or bool(s.truncated):
                break
        lengths.append(n)
        # The returned world is the restarted episode; the flags and metrics belong to the step.
        assert int(s.world.step) == 0 and int(s.info["goals_achieved"]) == ep.n_goals
        for x, y in zip(
            jax.tree_util.tree_leaves(s.world), jax.tree_util.tree_leaves(plain.world), strict=True
        ):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert lengths[0] == lengths[1] > 0
