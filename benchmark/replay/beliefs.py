"""Read an agent's `beliefs()` into one form the recorder can draw (goal bars, capability series).

Helpers report beliefs in their own shapes; `normalize(raw, names)` understands the ones the
benchmark's agents really return, and a generic fallback:

* `bip` (`agents.planners.bip.BeliefState.beliefs`): `{"predictor": "bip", "goal_top": [{"goal":
  [kind, x, r], "name", "p"}, ...], "capability_type_probs": {type: p}, "n_evidence_steps": n}`;
* the MCTS family (`agents.planners.mcts._MCTSBase.beliefs`): `{"predictor", "predictor_beliefs":
  {...the predictor's beliefs...}, "planned_goal": [kind, x, r], "last_root_visits": [[action,
  visits], ...], "searches", "bans"}` or, for a predictor without `beliefs()`, `"capability":
  <its capability_estimate()>`;
* the learned opponent model (`models.predictor`, the `om` predictor): `{"goal_distribution":
  [[[kind, x, r], p], ...], "capability": {"vector": [6 floats], "type_probs": [7 floats]}}`;
* generic: a dict of label -> number under a key containing `goal` (labels are goal strings) or
  `capab` (labels are capability types), other dicts of label -> number, numbers, lists of
  numbers.

`ours` and the other learned helpers (`agents.learned`) expose no beliefs (`beliefs()` returns
None), so their recordings have no beliefs panels.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from benchmark import config
from benchmark.world import types as T

CAP_TYPES = tuple(
    config.CAPABILITY_TYPES
)  # full, height, weight, open, close, toggle_on, toggle_off
CAP_NAMES = tuple(config.CAPABILITY_NAMES)  # the capability vector's components
TOP_GOALS = 8  # goal hypotheses drawn per step


@dataclasses.dataclass
class Beliefs:
    """One step's beliefs, normalised (fields are None / empty when the agent gives no such
    belief)."""

    predictor: str | None = None
    goal: list[tuple[str, float]] | None = None  # (goal string, p), most probable first
    capability_type: dict[str, float] | None = None  # over CAP_TYPES, in that order
    capability: list[float] | None = None  # the estimated capability vector (CAP_NAMES)
    planned_goal: str | None = None  # the goal a planner is working on
    root_visits: list[tuple[str, int]] = dataclasses.field(default_factory=list)
    scalars: dict[str, float] = dataclasses.field(default_factory=dict)
    dists: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)  # other labels
    lists: dict[str, list[float]] = dataclasses.field(default_factory=dict)  # other numbers

    def empty(self) -> bool:
        return not (
            self.goal or self.capability_type or self.capability is not None
            or self.planned_goal or self.scalars or self.dists or self.lists
        )  # fmt: skip


def goal_label(goal: Any, names: list[str]) -> str | None:
    """`[kind, x, r]` as the goal string `Episode.goal_strings` writes (`In(Potato_0, Pan_0)`)."""
    try:
        kind, x, r = (int(v) for v in goal)
    except (TypeError, ValueError):
        return None
    if not 0 <= kind < len(T.GOAL_KINDS):
        return None
    if x < 0 or x >= len(names):
        return T.GOAL_KINDS[kind]  # Wait (no object)
    return f"{T.GOAL_KINDS[kind]}({names[x]}" + (f", {names[r]})" if 0 <= r < len(names) else ")")


def is_number(x: Any) -> bool:
    return (
        isinstance(x, int | float | np.integer | np.floating)
        and not isinstance(x, bool | np.bool_)
        and bool(np.isfinite(x))
    )


def _numbers(value: Any) -> list[float] | None:
    if isinstance(value, list | tuple | np.ndarray) and len(value):
        try:
            arr = np.asarray(value, np.float64).ravel()
        except (TypeError, ValueError):
            return None
        if arr.size and np.all(np.isfinite(arr)):
            return arr.tolist()
    return None


def _label_numbers(value: Any) -> dict[str, float] | None:
    if isinstance(value, dict):
        items = {str(a): float(b) for a, b in value.items() if is_number(b)}
        return items or None
    return None


def _sorted_goals(pairs: list[tuple[str, float]]) -> list[tuple[str, float]]:
    merged: dict[str, float] = {}
    for label, p in pairs:
        merged[label] = merged.get(label, 0.0) + p
    return sorted(merged.items(), key=lambda lp: -lp[1])[:TOP_GOALS]


def _capability_types(value: Any) -> dict[str, float] | None:
    """A distribution over capability types: a dict keyed by type, or 7 numbers in CAP_TYPES
    order."""
    if isinstance(value, dict):
        d = _label_numbers(value)
        if d and set(d) <= set(CAP_TYPES):
            return {t: d.get(t, 0.0) for t in CAP_TYPES}
        return None
    nums = _numbers(value)
    if nums is not None and len(nums) == len(CAP_TYPES):
        return dict(zip(CAP_TYPES, nums, strict=True))
    return None


def normalize(raw: Any, names: list[str]) -> Beliefs | None:
    """`raw` (what `agent.beliefs()` returned) as `Beliefs`, or None when there is nothing to
    draw. `names` are the kitchen's entity names (to name goals given as `[kind, x, r]`)."""
    if not isinstance(raw, dict) or not raw:
        return None
    out = Beliefs()
    _read(raw, names, out, prefix="")
    return None if out.empty() else out


def _read(raw: dict, names: list[str], out: Beliefs, prefix: str) -> None:
    for key, value in raw.items():
        k = str(key)
        low = k.lower()
        if k == "predictor_beliefs" and isinstance(value, dict):
            _read(value, names, out, prefix)  # the planner's predictor: same formats
        elif k == "predictor" and isinstance(value, str):
            out.predictor = out.predictor or value
        elif k == "goal_top" and isinstance(value, list):  # bip
            pairs = []
            for item in value:
                if isinstance(item, dict) and is_number(item.get("p")):
                    label = item.get("name") or goal_label(item.get("goal"), names)
                    if label:
                        pairs.append((str(label), float(item["p"])))
            out.goal = _sorted_goals(pairs) or out.goal
        elif k == "goal_distribution" and isinstance(value, list):  # om: [[goal, p], ...]
            pairs = []
            for item in value:
                if isinstance(item, list | tuple) and len(item) == 2 and is_number(item[1]):
                    label = goal_label(item[0], names)
                    if label:
                        pairs.append((label, float(item[1])))
            out.goal = _sorted_goals(pairs) or out.goal
        elif k == "capability_type_probs":
            out.capability_type = _capability_types(value) or out.capability_type
        elif (
            k == "capability"
            and isinstance(value, dict)
            and ("vector" in value or "type_probs" in value)
        ):  # om's capability_estimate()
            vec = _numbers(value.get("vector"))
            if vec is not None and len(vec) == len(CAP_NAMES):
                out.capability = vec
            out.capability_type = _capability_types(value.get("type_probs")) or out.capability_type
        elif k == "planned_goal":
            out.planned_goal = goal_label(value, names) if value is not None else None
        elif k == "last_root_visits" and isinstance(value, list):
            out.root_visits = [
                (str(a), int(n)) for a, n in (v for v in value if len(v) == 2) if is_number(n)
            ]
        elif "goal" in low and (d := _label_numbers(value)) is not None:  # generic
            out.goal = _sorted_goals(list(d.items()))
        elif "capab" in low and (c := _capability_types(value)) is not None:
            out.capability_type = c
        elif "capab" in low and (v := _numbers(value)) is not None and len(v) == len(CAP_NAMES):
            out.capability = v
        elif is_number(value):
            out.scalars[prefix + k] = float(value)
        elif (d := _label_numbers(value)) is not None:
            out.dists[prefix + k] = d
        elif (v := _numbers(value)) is not None:
            out.lists[prefix + k] = v


def summary_markdown(b: Beliefs, true_goal: str | None, true_type: str, step: int) -> str:
    """The beliefs at one step as a short markdown document (the viewer's beliefs panel)."""
    lines = [
        f"**beliefs at step {step}**" + (f" (predictor `{b.predictor}`)" if b.predictor else "")
    ]
    if b.goal:
        lines += ["", "| goal | p | |", "|---|---|---|"]
        lines += [f"| {g} | {p:.3f} | {'**true**' if g == true_goal else ''} |" for g, p in b.goal]
        if true_goal is not None and true_goal not in dict(b.goal):
            lines.append(f"| {true_goal} | (not in the top {len(b.goal)}) | **true** |")
    if b.capability_type:
        lines += ["", "| capability type | p | |", "|---|---|---|"]
        lines += [
            f"| {t} | {p:.3f} | {'**true**' if t == true_type else ''} |"
            for t, p in b.capability_type.items()
        ]
    if b.capability is not None:
        lines += ["", "estimated capability: " + ", ".join(
            f"{n} {v:.2f}" for n, v in zip(CAP_NAMES, b.capability, strict=True))]  # fmt: skip
    if b.planned_goal:
        lines += ["", f"planned goal: {b.planned_goal}"]
    if b.root_visits:
        lines += ["", "search root visits: " + ", ".join(f"{a} {n}" for a, n in b.root_visits)]
    if b.scalars:
        lines += ["", ", ".join(f"{k} {v:g}" for k, v in b.scalars.items())]
    return "\n".join(lines)
