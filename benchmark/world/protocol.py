"""The evaluation protocol's episodes (SPEC 9): the 14 test task-capability pairs on kitchens 20-29,
each placement redrawn from sub-seeds until the main agent alone cannot finish it."""

from __future__ import annotations

import numpy as np

from benchmark import config
from benchmark.world.env import SmartHelpEnv, rollout
from benchmark.world.episodes import Episode, make_episode

REDRAW_BATCH = 16  # sub-seeds simulated at once


def main_alone_done(env: SmartHelpEnv, episodes: list[Episode]) -> np.ndarray:
    """bool per episode: does the main agent finish within the step limit with a helper that waits?"""
    final = rollout(env, env.episode(episodes))
    return np.asarray(final.terminated)


def make_test_episode(
    env: SmartHelpEnv, kitchen_id: int, task: str, capability_type: str, seed: int
) -> Episode:
    """The test episode of (kitchen, task, capability type, seed): the first sub-seed whose placement
    the main agent cannot finish alone (at the capability type's lowest level)."""
    if (task, capability_type) not in config.TEST_PAIRS:
        raise ValueError(
            f"({task}, {capability_type}) is not a test pair; the 14 pairs are "
            + ", ".join(f"{t}/{c}" for t, c in config.TEST_PAIRS)
        )
    kitchen = env.kitchen(kitchen_id)
    for start in range(0, config.MAX_REDRAWS, REDRAW_BATCH):
        eps = [
            make_episode(kitchen, task, capability_type, seed, sub_seed=s)
            for s in range(start, start + REDRAW_BATCH)
        ]
        done = main_alone_done(env, eps)
        for ep, d in zip(eps, done, strict=True):
            if not d:
                return ep
    raise RuntimeError(
        f"no placement of {task}/{capability_type} in kitchen {kitchen_id} (seed {seed}) needs help "
        f"within {config.MAX_REDRAWS} sub-seeds"
    )
