"""Goal predictors: the protocol the goal-conditioned planners read, and the registry of them.

A goal predictor (duck-typed; `models.predictor.OpponentGoalPredictor` implements the same) has:

* `reset(episode_info)` at the start of an episode;
* `update(observation)` once per step with the helper's numpy `Observation`;
* `goal_distribution() -> list[((kind, object_slot, receptacle_slot_or_-1), probability)]` over the
  main agent's current goal (kind ids from `benchmark.world.types.GOAL_KINDS`), summing to 1;
* `capability_estimate() -> {"vector": [6 floats], "type_probs": [7 floats]} | None`
  (type order `benchmark.config.CAPABILITY_TYPES`).

`make_predictor(name)` builds one by name: `bip` (Bayesian inverse planning, `agents.planners.bip`)
or `om` (the learned opponent model, imported lazily from `models.predictor`). `default_predictor()`
is `om` when `models.predictor` and its checkpoint are available, else `bip`.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Any, Protocol, runtime_checkable

import numpy as np

from benchmark import catalogue as cat
from benchmark import config
from benchmark.world import types as T

Goal = tuple[int, int, int]
PREDICTORS = ("bip", "om")


@runtime_checkable
class GoalPredictor(Protocol):
    def reset(self, episode_info: Any) -> None: ...

    def update(self, observation: Any) -> None: ...

    def goal_distribution(self) -> list[tuple[Goal, float]]: ...

    def capability_estimate(self) -> dict[str, list[float]] | None: ...


def om_available() -> tuple[bool, str]:
    """Whether the opponent-model predictor can be built here, and why not."""
    if importlib.util.find_spec("models.predictor") is None:
        return False, "models.predictor is not installed"
    try:
        mod = importlib.import_module("models.predictor")
    except Exception as e:  # a broken plugin must not break the planners
        return False, f"models.predictor failed to import: {type(e).__name__}: {e}"
    check = getattr(mod, "checkpoint_available", None)
    if callable(check):
        try:
            if not check():
                return False, "no opponent-model checkpoint"
        except Exception as e:
            return False, f"checkpoint check failed: {type(e).__name__}: {e}"
    return True, "ok"


def default_predictor() -> str:
    return "om" if om_available()[0] else "bip"


def make_predictor(name: str, **kwargs: Any) -> GoalPredictor:
    """A goal predictor by name (`bip` or `om`); a clear one-line error otherwise."""
    if name == "bip":
        from agents.planners.bip import BIPPredictor

        return BIPPredictor(**kwargs)
    if name == "om":
        ok, why = om_available()
        if not ok:
            raise ValueError(f"predictor 'om' is unavailable: {why}; use predictor=bip")
        from models.predictor import OpponentGoalPredictor

        return OpponentGoalPredictor(**kwargs)
    raise ValueError(f"unknown predictor {name!r}; valid: {', '.join(PREDICTORS)}")


def check_distribution(dist: list[tuple[Goal, float]]) -> None:
    """Raise ValueError unless `dist` is a goal distribution of the protocol."""
    total = 0.0
    for goal, p in dist:
        kind, x, r = goal
        if not (0 <= kind < len(T.GOAL_KINDS)) or not (-1 <= x < cat.N_SLOTS):
            raise ValueError(f"bad goal {goal!r}")
        if not (-1 <= r < cat.N_SLOTS) or not (0.0 <= p <= 1.0 + 1e-6):
            raise ValueError(f"bad entry {(goal, p)!r}")
        total += p
    if dist and abs(total - 1.0) > 1e-4:
        raise ValueError(f"probabilities sum to {total}, not 1")


def map_goal(dist: list[tuple[Goal, float]]) -> Goal | None:
    """The most probable goal (None for an empty distribution)."""
    return max(dist, key=lambda gp: gp[1])[0] if dist else None


def capability_vector(estimate: dict[str, list[float]] | None) -> np.ndarray:
    """The capability to plan with: the most probable type at its test level (or the estimate's
    vector when it has no type probabilities); full capability without an estimate."""
    from benchmark.world.episodes import capability_vector as cap_of

    if not estimate:
        return np.asarray(config.FULL_CAPABILITY, np.float32)
    probs = estimate.get("type_probs")
    if probs is not None and len(probs) == len(config.CAPABILITY_TYPES):
        return cap_of(config.CAPABILITY_TYPES[int(np.argmax(probs))])
    return np.clip(np.asarray(estimate["vector"], np.float32), 0.0, 1.0)
