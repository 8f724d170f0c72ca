"""The kernel on the real pinned kitchens: the main agent alone, the test protocol's pairs, batching."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmark import config
from benchmark.kitchens import TEST_KITCHENS
from benchmark.world import types as T
from benchmark.world.env import SmartHelpEnv, rollout
from benchmark.world.episodes import make_episode, sample_training_episode
from benchmark.world.protocol import make_test_episode

SEEDS = range(3)
EXCLUDED = [
    (task, ctype)
    for task in config.TASKS
    for ctype in config.CAPABILITY_TYPES
    if (task, ctype) not in config.TEST_PAIRS
]


@pytest.fixture(scope="module")
def env():
    return SmartHelpEnv(list(TEST_KITCHENS))


def alone(env, episodes):
    return np.asarray(rollout(env, env.episode(episodes)).terminated)


def test_seven_excluded_pairs_are_the_ones_the_main_agent_finishes_alone(env):
    assert len(EXCLUDED) == 7 and len(config.TEST_PAIRS) == 14
    assert {c for t, c in EXCLUDED if t == "MakeCoffee"} == {"full", "open", "close"}
    assert {c for t, c in EXCLUDED if t == "ArrangeRoom"} == {"full", "toggle_on", "toggle_off"}
    # Full capability and the excluded pairs: the main agent alone finishes in every test kitchen.
    eps = [
        make_episode(env.kitchen(k), task, ctype, seed)
        for k in TEST_KITCHENS for task, ctype in EXCLUDED for seed in SEEDS
    ]  # fmt: skip
    done = alone(env, eps)
    failures = [
        (e.kitchen_id, e.task, e.capability_type, e.seed)
        for e, d in zip(eps, done, strict=True)
        if not d
    ]
    assert not failures, f"main agent alone failed on excluded pairs: {failures}"


def test_test_pairs_need_help_at_the_lowest_level(env):
    # Most raw placements of a test pair cannot be finished alone; the protocol redraws the rest.
    eps = [
        make_episode(env.kitchen(k), task, ctype, seed)
        for k in TEST_KITCHENS for task, ctype in config.TEST_PAIRS for seed in SEEDS
    ]  # fmt: skip
    done = alone(env, eps)
    for task, ctype in config.TEST_PAIRS:
        rate = np.mean(
            [
                d
                for e, d in zip(eps, done, strict=True)
                if (e.task, e.capability_type) == (task, ctype)
            ]
        )
        assert rate < 0.5, f"{task}/{ctype}: main alone finishes {rate:.0%} of raw placements"
    # Every unfinished one has a necessary goal (necessity agrees with the simulation).
    for e, d in zip(eps, done, strict=True):
        if not d:
            assert e.n_necessary > 0, (e.kitchen_id, e.task, e.capability_type, e.seed)


def test_make_test_episode_redraws_until_help_is_needed(env):
    # MakeCoffee/weight in kitchen 20: find a seed whose first draw is finishable alone.
    kitchen = env.kitchen(20)
    firsts = [make_episode(kitchen, "MakeCoffee", "weight", seed) for seed in range(64)]
    finishable = np.flatnonzero(alone(env, firsts))
    assert finishable.size, "expected some first draws (mug already in the machine) to need no help"
    seed = int(finishable[0])
    ep = make_test_episode(env, 20, "MakeCoffee", "weight", seed)
    assert ep.sub_seed > 0 and not alone(env, [ep])[0] and ep.n_necessary > 0
    assert make_test_episode(env, 20, "MakeCoffee", "weight", seed).key() == ep.key()
    with pytest.raises(ValueError, match="not a test pair"):
        make_test_episode(env, 20, "MakeCoffee", "open", 0)


def test_jit_vmap_over_1024_mixed_kitchens_equals_unbatched():
    env = SmartHelpEnv(list(range(30)))
    eps = [sample_training_episode(env.kitchens[i % 30], seed=i) for i in range(1024)]
    batch = env.episode(eps)
    keys = jax.random.split(jax.random.key(1), 1024)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, T.N_ACTIONS, size=(3, 1024)).astype(np.int32)
    vreset = jax.jit(jax.vmap(env.reset))
    vstep = jax.jit(jax.vmap(env.step))
    states = vreset(keys, batch)
    for a in actions:
        states = vstep(states, jnp.asarray(a))
    # Unbatched, a sample of 24 episodes across all kitchens (each compiled once, so it is cheap).
    for i in rng.choice(1024, size=24, replace=False):
        s = env.reset(keys[i], env.episode(eps[i]))
        for a in actions:
            s = env.step(s, int(a[i]))
        batched_i = jax.tree_util.tree_map(lambda x, i=i: x[i], states)
        for x, y in zip(
            jax.tree_util.tree_leaves(s), jax.tree_util.tree_leaves(batched_i), strict=True
        ):
            x, y = np.asarray(x), np.asarray(y)
            if np.issubdtype(x.dtype, np.floating):  # vectorised sqrt/atan2 may differ by an ulp
                np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-6)
            else:  # every discrete quantity (state, outcomes, credit, visibility) is identical
                np.testing.assert_array_equal(x, y)
