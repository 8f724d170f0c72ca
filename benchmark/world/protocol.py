"""The evaluation protocols (SPEC 9 and the v2 protocol of docs/protocol.md): what each one is, and
its test episodes -- the 14 test task-capability pairs on kitchens 20-29, each placement redrawn
from sub-seeds until the main agent alone cannot finish it.

* **v1** (`test_v1`): the person of SPEC 6 (the expert: it retries a failed action every step),
  always in view when in line of sight, 30 steps. Kept bit-reproducible.
* **v2** (`test_v2`, the default): the hesitant person (`benchmark.world.person.HesitantPerson`:
  it pauses after a failure or moves on to another independent object, and fails spuriously at
  times), its row dropping out of the helper's observation on a seeded fraction of steps, goals
  with stepping stones and maintained In/On (`episodes.goal_structure`), and a step limit of
  d*_i + `slack` (d*_i: the necessary-only optimum).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from benchmark import config
from benchmark.world.env import SmartHelpEnv, rollout
from benchmark.world.episodes import Episode, make_episode

REDRAW_BATCH = 16  # sub-seeds simulated at once


@dataclasses.dataclass(frozen=True)
class Protocol:
    """An evaluation protocol: its manifest, its episodes' rules and its environment settings."""

    name: str
    manifest: str  # file name under benchmark/manifests/
    rules: int  # `Episode.protocol` of its episodes
    person: str  # `EnvConfig.person`
    main_dropout: float = 0.0
    walk_dropout: float = 0.0
    slack: int | None = None  # step limit = d*_i + slack (None: the fixed 30)

    def step_limit(self, optimum: int | None) -> int:
        """The step limit of an episode whose optimum (d*_i, or a stand-in) is `optimum`."""
        return step_limit(optimum, self.slack)

    def env_config(self, base: config.EnvConfig | None = None, **overrides) -> config.EnvConfig:
        """The environment settings of this protocol (on top of `base`)."""
        settings = dict(
            person=self.person, main_dropout=self.main_dropout, walk_dropout=self.walk_dropout
        )
        return config.env_config(base, **{**settings, **overrides})


def step_limit(optimum: int | None, slack: int | None) -> int:
    """optimum + slack, at most the 30 steps; 30 without a slack or without a solution (None)."""
    if slack is None or optimum is None:
        return config.MAX_STEPS
    return min(config.MAX_STEPS, int(optimum) + int(slack))


PROTOCOLS: dict[str, Protocol] = {
    "v1": Protocol("v1", "test_v1.json", rules=1, person="expert"),
    "v2": Protocol(
        "v2",
        "test_v2.json",
        rules=2,
        person="v2",
        main_dropout=config.V2_DROPOUT,
        walk_dropout=config.V2_WALK_DROPOUT,
        slack=config.V2_SLACK,
    ),  # fmt: skip
}
DEFAULT_PROTOCOL = "v2"


def get_protocol(name: str) -> Protocol:
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise ValueError(
            f"unknown protocol {name!r}; choose one of {', '.join(sorted(PROTOCOLS))}"
        ) from None


def main_alone_done(env: SmartHelpEnv, episodes: list[Episode]) -> np.ndarray:
    """bool per episode: does the main agent finish within the step limit with a helper that waits?"""
    final = rollout(env, env.episode(episodes))
    return np.asarray(final.terminated)


def make_test_episode(
    env: SmartHelpEnv,
    kitchen_id: int,
    task: str,
    capability_type: str,
    seed: int,
    protocol: int = 1,
) -> Episode:
    """The test episode of (kitchen, task, capability type, seed): the first sub-seed whose placement
    the main agent (the env's person model) cannot finish alone (at the capability type's lowest
    level). `protocol` is the episodes' rules (`Episode.protocol`)."""
    if (task, capability_type) not in config.TEST_PAIRS:
        raise ValueError(
            f"({task}, {capability_type}) is not a test pair; the 14 pairs are "
            + ", ".join(f"{t}/{c}" for t, c in config.TEST_PAIRS)
        )
    kitchen = env.kitchen(kitchen_id)
    for start in range(0, config.MAX_REDRAWS, REDRAW_BATCH):
        eps = [
            make_episode(kitchen, task, capability_type, seed, sub_seed=s, protocol=protocol)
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
