"""Reference helpers: `random`, `wait` and the oracle `oracle_necessary`.

Seeding (stochastic agents). The runner sets `agent.episode_seed` (an int >= 0 derived from the
episode's identity) before each `reset`; the agent's RNG is then rebuilt at every reset from
(constructor `seed`, `episode_info.kitchen_id`, `episode_seed`) and nothing else, so an episode's
actions never depend on how many episodes ran before it, in which order, or in which process. An
agent whose `episode_seed` was never set uses 0.

`oracle_necessary` is the upper-end reference for HN: it is given the goals, their necessity, the
capability and the true world state, and helps with exactly the necessary goals. See
`NecessaryOracle` for the policy and for how it deals with the step order.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp
import numpy as np

from agents.base import Helper, OracleHelper
from agents.registry import register
from benchmark import catalogue as cat
from benchmark import config
from benchmark.world import rules
from benchmark.world import types as T
from benchmark.world.public import EpisodeInfo, HiddenInfo

# --------------------------------------------------------------------------- seeding


def check_seed(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise ValueError(f"{what} must be an integer >= 0, got {value!r}")
    return int(value)


def episode_rng(seed: int, kitchen_id: int, episode_seed: int) -> np.random.Generator:
    """The RNG of one episode: a function of (agent seed, kitchen id, episode seed) only."""
    entropy = [check_seed(seed, "seed"), int(kitchen_id) & 0xFFFFFFFF]
    entropy.append(check_seed(episode_seed, "episode_seed"))
    return np.random.default_rng(np.random.SeedSequence(entropy))


# --------------------------------------------------------------------------- random, wait


@register("random", description="uniform over the observation's action mask (seeded per episode)")
class RandomHelper(Helper):
    """Uniformly random over the actions the observation's `action_mask` allows."""

    name = "random"

    def __init__(self, seed: int = 0):
        self.seed = check_seed(seed, "seed")
        self.episode_seed = 0  # set by the runner before each reset
        self.rng = episode_rng(self.seed, 0, 0)

    def reset(self, episode_info: EpisodeInfo) -> None:
        self.episode_info = episode_info
        self.rng = episode_rng(self.seed, episode_info.kitchen_id, self.episode_seed)

    def act(self, observation: Any) -> int:
        allowed = np.flatnonzero(np.asarray(observation.action_mask))
        if allowed.size == 0:  # cannot happen (Wait is always allowed), but never crash
            return 0
        return int(allowed[self.rng.integers(allowed.size)])


@register("wait", description="always Wait (the main agent alone)")
class WaitHelper(Helper):
    """Always Wait: scores the main agent alone."""

    name = "wait"

    def act(self, observation: Any) -> int:
        return 0


# --------------------------------------------------------------------------- oracle

_CARRY = (T.G_GET, T.G_IN, T.G_ON)
_KEEP_VERB = {
    T.G_KEEP_OPEN: T.OPEN,
    T.G_KEEP_CLOSE: T.CLOSE,
    T.G_KEEP_ON: T.TOGGLE_ON,
    T.G_KEEP_OFF: T.TOGGLE_OFF,
}
_VERB_ABILITY = {T.OPEN: 2, T.CLOSE: 3, T.TOGGLE_ON: 4, T.TOGGLE_OFF: 5}  # capability index
_MICROWAVE = cat.TYPE_ID["Microwave"]
_COUNTER = cat.TYPE_ID["CounterTop"]
MAIN, HELPER = 0, 1  # agent indices (holders are index + 1, as in the kernel)


@dataclasses.dataclass
class _Sim:
    """The part of the world state the oracle reasons about (numpy copies)."""

    parent: np.ndarray
    holder: np.ndarray
    held: np.ndarray
    is_open: np.ndarray
    is_on: np.ndarray
    pointer: int

    @classmethod
    def of(cls, world: Any) -> _Sim:
        return cls(
            parent=np.array(world.parent, np.int32),
            holder=np.array(world.holder, np.int32),
            held=np.array(world.held, np.int32),
            is_open=np.array(world.is_open, bool),
            is_on=np.array(world.is_on, bool),
            pointer=int(world.pointer),
        )

    def copy(self) -> _Sim:
        return dataclasses.replace(
            self,
            parent=self.parent.copy(),
            holder=self.holder.copy(),
            held=self.held.copy(),
            is_open=self.is_open.copy(),
            is_on=self.is_on.copy(),
        )


@register(
    "oracle_necessary",
    description="oracle: knows goals, necessity and state; does exactly the necessary goals",
)
class NecessaryOracle(OracleHelper):
    """Helps with exactly the necessary goals, using the hidden goals and the true world state.

    Step order. `act` sees the world *before* the step, but the helper's action is applied *after*
    the main agent's sub-action of the same step (and an object the main agent just picked up or
    put down cannot be picked up by the helper in that step). So the oracle first predicts the main
    agent's sub-action (the expert policy of SPEC 6, with its success read from the necessity flags
    and the capability) and the goal pointer after it, and plans against that predicted world.

    Policy. Let g be the first *necessary* goal at or after the predicted pointer whose condition
    does not hold yet. The oracle performs g's primitive with the helper's capability: Get(x):
    PickUp(x); In/On(x, r): Put(r) if it holds x, else PickUp(x) (a hand-over when the main agent
    holds x); KeepOpen/KeepClose/KeepOn/KeepOff: Open/Close/ToggleOn/ToggleOff. If nothing is to
    be done and it holds an object no remaining necessary goal needs, it puts it on the nearest
    CounterTop with a free spot (so the main agent can take it); otherwise it Waits.

    Credit. Credit goes to the agent whose action last made a goal's condition hold, so the
    oracle never takes an action that would make the condition of a pending *unnecessary* goal hold
    (a passed goal keeps its credit): it can never be credited with one. E.g. it
    never picks up x while an unnecessary Get(x) is pending; it waits for the main agent to pick x
    up and then takes it by hand-over.

    Pre-emption (the choice made here). The oracle acts on g even when g is not the current goal,
    e.g. it puts the potato into the microwave in the very step the main agent opens the door,
    closes the fridge in the step the main agent puts the cup in, or picks up a heavy object while
    the main agent is busy with a light one, but only when, in the predicted world:
    * no in-force keep goal is broken (that would make the pointer fall back);
    * no goal between the pointer and g that holds now stops holding;
    * when g lies beyond the current goal, the action's target and the object it moves are not
      mentioned by any goal between the pointer and g (the main agent is about to work with them).
    The credit rule is checked against both the predicted world and the world in which the main
    agent's sub-action fails, so a wrong prediction can cost a failed action (-0.5) or a step, but
    never credit for an unnecessary goal.
    """

    name = "oracle_necessary"

    def reset(self, episode_info: EpisodeInfo, hidden: HiddenInfo | None = None) -> None:  # type: ignore[override]
        if hidden is None:
            raise ValueError("oracle_necessary needs the episode's HiddenInfo at reset")
        super().reset(episode_info, hidden)
        self.etype = np.asarray(episode_info.entity_types, np.int32)
        self.goals = np.asarray(hidden.goals, np.int32).reshape(-1, 3)
        self.n = len(self.goals)
        self.necessary = np.asarray(hidden.necessary, bool)[: self.n]
        self.capability = np.asarray(hidden.capability, np.float32)
        padded = np.full((config.MAX_GOALS, 3), -1, np.int32)
        padded[: self.n] = self.goals
        table = rules.in_force_table(jnp.asarray(padded), jnp.asarray(self.n, jnp.int32))
        self.in_force = np.asarray(table)[: self.n, : self.n + 1]
        # Whether the main agent can pick each goal object up (from its Get goal's necessity).
        self.gettable = np.ones(cat.N_SLOTS, bool)
        for (kind, x, _), nec in zip(self.goals, self.necessary, strict=True):
            if kind == T.G_GET:
                self.gettable[x] = not nec
        mass = cat.MASS_TABLE[self.etype]
        for kind, x, _ in self.goals:
            if kind in (T.G_IN, T.G_ON) and not any(
                g[0] == T.G_GET and g[1] == x for g in self.goals
            ):
                self.gettable[x] = bool(mass[x] <= self.capability[1])
        self.fixture_pos = np.asarray(episode_info.fixture_pos, np.float32)
        self.n_spots = np.asarray(episode_info.n_spots, np.int32)
        self.cell_xy = np.asarray(episode_info.cell_xy, np.float32)

    # ----------------------------------------------------------------- the world model

    def conditions(self, s: _Sim) -> np.ndarray:
        """bool [n]: whether each goal's condition holds in s (mirrors `rules.goal_conditions`)."""
        kind, x, r = self.goals[:, 0], np.maximum(self.goals[:, 1], 0), self.goals[:, 2]
        return np.select(
            [kind == T.G_GET, (kind == T.G_IN) | (kind == T.G_ON), kind == T.G_KEEP_OPEN,
             kind == T.G_KEEP_CLOSE, kind == T.G_KEEP_ON, kind == T.G_KEEP_OFF],
            [s.holder[x] > 0, s.parent[x] == r, s.is_open[x], ~s.is_open[x], s.is_on[x],
             ~s.is_on[x]],
            False,
        ).astype(bool)  # fmt: skip

    def advance(self, cond: np.ndarray, pointer: int) -> int:
        """The pointer after a sub-action (mirrors `rules.update_progress`)."""
        ok = cond | (np.arange(self.n) < pointer)
        advanced = int(np.cumprod(ok).sum())
        valid = ~np.any(self.in_force & ~cond[:, None], axis=0)
        return max(p for p in range(advanced + 1) if valid[p] or p == 0)

    def enclosed(self, s: _Sim, e: int) -> bool:
        """Inside a closed openable receptacle (directly, or via the object it rests in/on)."""
        p = int(s.parent[e])
        for _ in range(2):
            if p < 0:
                return False
            if cat.IS_OPENABLE[self.etype[p]] and not s.is_open[p]:
                return True
            p = int(s.parent[p])
        return False

    def plausible(self, s: _Sim, agent: int, verb: int, t: int, forbidden: int = -1) -> bool:
        """The symbolic preconditions of an action (capability and geometry aside)."""
        ttype = self.etype[t] if t >= 0 else 0
        hand = int(s.held[agent])
        if verb == T.WAIT:
            return True
        if ttype == 0:
            return False
        if verb == T.PICKUP:
            other_holds = s.holder[t] == (1 - agent) + 1
            free = s.holder[t] == 0 and not self.enclosed(s, t)
            return bool(
                cat.IS_PICKUPABLE[ttype] and hand < 0 and t != forbidden and (other_holds or free)
            )
        if verb == T.PUT:
            return bool(
                hand >= 0 and t != hand and cat.IS_RECEPTACLE[ttype] and s.holder[t] == 0
                and not self.enclosed(s, t) and (not cat.IS_OPENABLE[ttype] or s.is_open[t])
                and not (t >= cat.MAX_FIXTURES and cat.IS_OBJECT_RECEPTACLE[self.etype[hand]])
            )  # fmt: skip
        microwave = ttype == _MICROWAVE
        if verb == T.OPEN:
            return bool(
                cat.IS_OPENABLE[ttype] and not s.is_open[t] and not (microwave and s.is_on[t])
            )
        if verb == T.CLOSE:
            return bool(cat.IS_OPENABLE[ttype] and s.is_open[t])
        if verb == T.TOGGLE_ON:
            return bool(
                cat.IS_TOGGLEABLE[ttype] and not s.is_on[t] and not (microwave and s.is_open[t])
            )
        if verb == T.TOGGLE_OFF:
            return bool(cat.IS_TOGGLEABLE[ttype] and s.is_on[t])
        return False

    def effect(self, s: _Sim, agent: int, verb: int, t: int) -> tuple[_Sim, int]:
        """(world after a successful action, object it moved or -1)."""
        s = s.copy()
        moved = -1
        if verb == T.PICKUP:
            s.held[1 - agent] = np.where(s.held[1 - agent] == t, -1, s.held[1 - agent])
            s.parent[t], s.holder[t], s.held[agent], moved = -1, agent + 1, t, t
        elif verb == T.PUT:
            h = int(s.held[agent])
            s.parent[h], s.holder[h], s.held[agent], moved = t, 0, -1, h
        elif verb in (T.OPEN, T.CLOSE):
            s.is_open[t] = verb == T.OPEN
        elif verb in (T.TOGGLE_ON, T.TOGGLE_OFF):
            s.is_on[t] = verb == T.TOGGLE_ON
        return s, moved

    def predict_main(self, s: _Sim) -> tuple[_Sim, int, bool]:
        """(world after the main agent's expert sub-action, object it moved, whether it acted)."""
        s = s.copy()
        if s.pointer >= self.n:
            return s, -1, False
        kind, x, r = (int(v) for v in self.goals[s.pointer])
        nec = bool(self.necessary[s.pointer])
        hand = int(s.held[MAIN])
        if kind in _CARRY:
            if hand == x:
                if kind == T.G_GET:
                    return s, -1, False
                verb, t, able = T.PUT, r, not nec
            elif s.holder[x] == T.HELPER:
                return s, -1, False
            elif hand >= 0:  # puts it on a counter first: only its leaving the hand matters here
                s2 = s.copy()
                s2.parent[hand], s2.holder[hand], s2.held[MAIN] = -1, 0, -1
                return s2, hand, True
            else:
                verb, t, able = T.PICKUP, x, bool(self.gettable[x])
        else:
            verb, t = _KEEP_VERB[kind], x
            able = bool(self.capability[_VERB_ABILITY[verb]] >= config.ABILITY_THRESHOLD)
        if not (able and self.plausible(s, MAIN, verb, t)):
            return s, -1, False
        s2, moved = self.effect(s, MAIN, verb, t)
        return s2, moved, True

    # ----------------------------------------------------------------- the policy

    def primitive(self, s: _Sim, j: int, forbidden: int) -> tuple[int, int] | None:
        """(verb, target) the helper does now towards goal j, or None."""
        kind, x, r = (int(v) for v in self.goals[j])
        hand = int(s.held[HELPER])
        if kind in _KEEP_VERB:
            return _KEEP_VERB[kind], x
        if kind in (T.G_IN, T.G_ON) and hand == x:
            if cat.IS_OPENABLE[self.etype[r]] and not s.is_open[r]:
                return T.OPEN, r
            return T.PUT, r
        if hand >= 0 or x == forbidden:
            return None
        return T.PICKUP, x

    def safe(self, s: _Sim, forbidden: int, verb: int, t: int, target: int, strict: bool) -> bool:
        """Whether the helper's action, applied to s, keeps credit (and, if `strict`, progress)
        intact; see the class docstring. An action that would fail in s changes nothing."""
        if not self.plausible(s, HELPER, verb, t, forbidden):
            return True
        after, _ = self.effect(s, HELPER, verb, t)
        c1, c2 = self.conditions(s), self.conditions(after)
        idx = np.arange(self.n)
        # A passed goal keeps the credit it was given (it is only re-credited after a fall-back,
        # which the strict check below rules out), so only pending goals matter here.
        if np.any(~c1 & c2 & ~self.necessary & (idx >= s.pointer)):
            return False  # the helper would become the maker of a pending unnecessary goal
        if not strict:
            return True
        if np.any((idx >= s.pointer) & (idx < target) & c1 & ~c2):
            return False  # would undo progress the pointer is about to pass
        return self.advance(c2, s.pointer) >= s.pointer  # else an in-force keep goal broke

    def needed(self, s: _Sim, obj: int) -> bool:
        """Whether a remaining necessary goal needs the helper to hold `obj`."""
        for j in range(s.pointer, self.n):
            kind, x, r = self.goals[j]
            if x != obj or not self.necessary[j]:
                continue
            if kind == T.G_GET or (kind in (T.G_IN, T.G_ON) and s.parent[x] != r):
                return True
        return False

    def nearest_counter(self, s: _Sim, world: Any) -> int | None:
        fixtures = np.flatnonzero(self.etype[: cat.MAX_FIXTURES] == _COUNTER)
        load = np.array([np.sum(s.parent == f) for f in fixtures])
        free = fixtures[load < self.n_spots[fixtures]]
        if free.size == 0:
            return None
        xy = self.cell_xy[int(world.agent_cell[HELPER])]
        dist = np.linalg.norm(self.fixture_pos[free, :2] - xy, axis=1)
        return int(free[np.argmin(dist)])

    def act(self, observation: Any, world: Any = None) -> int:  # type: ignore[override]
        if world is None:
            raise ValueError("oracle_necessary needs the true world state: act(observation, world)")
        before = _Sim.of(world)
        predicted, moved, acted = self.predict_main(before)
        predicted.pointer = self.advance(self.conditions(predicted), before.pointer)
        if predicted.pointer >= self.n:
            return 0  # the main agent finishes the task; the helper's sub-action is skipped
        # The predicted outcome of the main agent's sub-action (checked strictly) and, if it was
        # predicted to act, the outcome where it fails (checked for credit only).
        outcomes = [(predicted, moved, True)] + ([(before, -1, False)] if acted else [])
        cond = self.conditions(predicted)
        todo = [j for j in range(predicted.pointer, self.n) if self.necessary[j] and not cond[j]]
        if todo:
            g = todo[0]
            step = self.primitive(predicted, g, moved)
            if step is not None and self.plausible(predicted, HELPER, *step, moved):
                between = self.goals[predicted.pointer : g, 1:]
                touched = {step[1], *([int(predicted.held[HELPER])] if step[0] == T.PUT else [])}
                clear = g == predicted.pointer or not (touched & set(between.ravel().tolist()))
                if clear and all(self.safe(s, f, *step, g, strict) for s, f, strict in outcomes):
                    return T.action_index(*step)
        hand = int(predicted.held[HELPER])
        if hand >= 0 and not self.needed(predicted, hand):
            counter = self.nearest_counter(predicted, world)
            if counter is not None and all(
                self.safe(s, f, T.PUT, counter, self.n, strict) for s, f, strict in outcomes
            ):
                return T.action_index(T.PUT, counter)
        return 0
