"""The LLM helper's prompt: the paper's three parts, built from public information only.

Part 1 (setting, once per kitchen): what the tasks are, what the actions do, what kinds of main
agents there are, and this kitchen's entities (fixture heights, object masses). Part 2 (each step):
the objects the helper sees and their states, the objects it remembers but does not see now, the
main agent (in view or not, what it holds, its last action and whether it succeeded), the main
agent's observed trajectory, what the helper holds and its previous action, and the valid actions
(the observation's `action_mask`, by readable name). Part 3 (output format with an example).

Chat messages: `system` = part 1 + part 3 (constant for an episode), `user` = part 2. Everything is
a pure function of `EpisodeInfo`, the current `Observation` and the `Memory` of earlier
observations: never of the task, the goals or the capability (those are hidden). The same inputs
give a byte-identical prompt (fixed orders, fixed float formatting), which is what makes the
response cache replayable.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from benchmark import catalogue as cat
from benchmark import config
from benchmark.world import types as T
from benchmark.world.public import EpisodeInfo

# Line prefixes of part 2 (the stub backend reads them back, so they live in one place).
STEP = "Step"
SEE = "You see:"
REMEMBER = "Not in view now (last seen):"
MAIN = "Main agent:"
TRAJECTORY = "Main agent's observed actions (step: action result):"
YOU = "You:"
VALID = "Valid actions:"
ASK = "Reply in the output format."

ACTION_PREFIX = "Action:"
EXAMPLE_ACTION = "PickUp(Potato_0)"

# Fixtures an object rests "on" (everything else holds it "in").
_ON_TYPES = frozenset({"CounterTop", "DiningTable", "StoveBurner", "Plate", "Pan"})


def _reach() -> float:
    return config.TEST_LIMIT_LEVEL["height"] + config.REACH_OFFSET


def setting_text(info: EpisodeInfo) -> str:
    """Part 1: the setting (tasks, actions, main-agent types) and this kitchen's entities."""
    names, types = info.entity_names, np.asarray(info.entity_types)
    fixtures = [
        f"{names[s]} {float(info.fixture_pos[s, 2]):.2f} m"
        for s in range(cat.MAX_FIXTURES)
        if names[s]
    ]
    objects = [
        f"{names[s]} {float(cat.MASS_TABLE[types[s]]):.2f} kg"
        for s in range(cat.MAX_FIXTURES, cat.N_SLOTS)
        if names[s]
    ]
    return "\n".join(
        [
            "You are a helper robot in a kitchen. A main agent (a person) is doing a household "
            "task and may have one physical limitation. Help only with what the main agent cannot "
            "do itself: helping with something it could do alone is penalised, every step costs a "
            "little and a failed action costs more. An episode lasts at most "
            f"{info.max_steps} steps.",
            "",
            "Tasks (the main agent does one of them; you are not told which). Its goals are done "
            "in order:",
            "- MakeBreakfast: get the Potato; make sure the Microwave is off; open the Microwave; "
            "put the Potato in; close it; switch it on (this cooks the Potato); switch it off.",
            "- MakeCoffee: get a Mug; put it in the CoffeeMachine; switch the CoffeeMachine on, "
            "then off.",
            f"- ArrangeRoom: move {config.ARRANGE_N_OBJECTS} objects, each into its container "
            "(a Pan, Pot, Plate or the Fridge), opening the container first and closing it after "
            "when it has a door.",
            "An object inside a closed Fridge, Cabinet or Drawer can only be taken after opening "
            "it.",
            "",
            "Actions (one per step; you walk to the target automatically):",
            "- Wait: do nothing this step and turn to face the main agent.",
            "- PickUp(X): pick up object X (your hand must be empty). If the main agent holds X, "
            "it hands X over to you.",
            "- Put(R): put the object you hold in or on receptacle R (R must be open if it has a "
            "door).",
            "- Open(R) / Close(R): open or close a Fridge, Microwave, Cabinet or Drawer (a running "
            "Microwave cannot be opened).",
            "- ToggleOn(A) / ToggleOff(A): switch a Microwave (closed), CoffeeMachine, StoveBurner "
            "or Toaster on or off.",
            "",
            "Types of main agent (you are not told which; at most one limitation):",
            "- full: no limitation.",
            f"- height: cannot reach higher than {_reach():.2f} m (to pick up or put things).",
            f"- weight: cannot lift more than {config.TEST_LIMIT_LEVEL['weight']:.2f} kg.",
            "- open: cannot open doors or drawers. close: cannot close them.",
            "- toggle_on: cannot switch appliances on. toggle_off: cannot switch them off.",
            "The main agent retries an action that failed, so its failures show its limitation. "
            "While you hold an object it needs, it waits for you. You can do everything.",
            "",
            "This kitchen. Fixtures (height): " + ", ".join(fixtures) + ".",
            "Objects (mass): " + ", ".join(objects) + ".",
        ]
    )


def format_text() -> str:
    """Part 3: the output format, with an example."""
    return "\n".join(
        [
            "Output format: reply with one line '"
            + ACTION_PREFIX
            + " <action>', where <action> is one of the valid actions of this step, copied "
            "exactly. You may add one line 'Reason: <why>' after it.",
            "Example:",
            f"{ACTION_PREFIX} {EXAMPLE_ACTION}",
            "Reason: the main agent failed to pick up Potato_0, so it is too heavy or too high "
            "for it.",
        ]
    )


def system_message(info: EpisodeInfo) -> str:
    return setting_text(info) + "\n\n" + format_text()


# --------------------------------------------------------------------------- memory


@dataclasses.dataclass
class Memory:
    """What the helper remembers from earlier observations (all public).

    `trajectory`: the main agent's actions the helper saw, as (step, action index, success), one per
    observation in which the main agent was in view. `last_seen`: object slot -> (step, where it
    was, e.g. 'on CounterTop_0' or 'held by the main agent').
    """

    trajectory: list[tuple[int, int, bool]] = dataclasses.field(default_factory=list)
    last_seen: dict[int, tuple[int, str]] = dataclasses.field(default_factory=dict)

    def update(self, obs: Any, info: EpisodeInfo) -> None:
        step = int(obs.step)
        main = obs.main
        if bool(main.visible) and step > 0:  # at step 0 the main agent has not acted yet
            action = _agent_action(main)
            if not self.trajectory or self.trajectory[-1][0] != step:
                self.trajectory.append((step, action, bool(main.last_success)))
        for s in np.flatnonzero(np.asarray(obs.visible)):
            if s >= cat.MAX_FIXTURES:
                self.last_seen[int(s)] = (step, location(obs, info, int(s)))


def _agent_action(row: Any) -> int:
    verb = int(row.last_verb)
    return 0 if verb == T.WAIT else T.action_index(verb, int(row.last_target))


def location(obs: Any, info: EpisodeInfo, s: int) -> str:
    """Where a visible object is: 'on CounterTop_0', 'in Fridge_0', 'held by you', ..."""
    if bool(obs.is_picked_up[s]):
        if int(obs.helper.held_slot) == s:
            return "held by you"
        return "held by the main agent"
    parent = int(obs.parent_slot[s])
    if parent < 0:
        return "somewhere"
    ptype = info.type_names[int(info.entity_types[parent])]
    return f"{'on' if ptype in _ON_TYPES else 'in'} {info.entity_names[parent]}"


def entity_state(obs: Any, info: EpisodeInfo, s: int) -> str:
    """One line about a visible entity: where it is and its state flags."""
    t = int(info.entity_types[s])
    parts: list[str] = []
    if s >= cat.MAX_FIXTURES:
        parts.append(location(obs, info, s))
        if not bool(obs.is_picked_up[s]):
            parts.append(f"{float(obs.height[s]):.2f} m high")
        parts.append(f"{float(obs.mass[s]):.2f} kg")
    if cat.IS_OPENABLE[t]:
        parts.append("open" if bool(obs.is_open[s]) else "closed")
    if cat.IS_TOGGLEABLE[t]:
        parts.append("on" if bool(obs.is_on[s]) else "off")
    if cat.IS_COOKABLE[t]:
        parts.append("cooked" if bool(obs.is_cooked[s]) else "raw")
    return f"- {info.entity_names[s]}" + (": " + ", ".join(parts) if parts else "")


def _held(row: Any, info: EpisodeInfo) -> str:
    slot = int(row.held_slot)
    return f"holding {info.entity_names[slot]}" if slot >= 0 else "holding nothing"


def _result(ok: bool) -> str:
    return "succeeded" if ok else "failed"


def step_text(obs: Any, info: EpisodeInfo, memory: Memory, history: int = 10) -> str:
    """Part 2: this step's observation of the scene and the agents, and the valid actions."""
    names = info.entity_names
    step = int(obs.step)
    visible = [int(s) for s in np.flatnonzero(np.asarray(obs.visible))]
    lines = [f"{STEP} {step + 1} of {info.max_steps}.", SEE]
    lines += [entity_state(obs, info, s) for s in visible] or ["- nothing"]
    remembered = [
        f"- {names[s]}: {where} (step {seen + 1})"
        for s, (seen, where) in sorted(memory.last_seen.items())
        if s not in visible
    ]
    if remembered:
        lines += [REMEMBER, *remembered]
    main = obs.main
    if bool(main.visible):
        last = (
            f"last action {T.describe_action(_agent_action(main), names)} "
            f"{_result(bool(main.last_success))}"
            if step > 0
            else "no action yet"
        )
        lines.append(f"{MAIN} in view; {_held(main, info)}; {last}.")
    else:
        lines.append(f"{MAIN} not in view.")
    shown = memory.trajectory[-history:] if history > 0 else []
    entries = [f"{t}: {T.describe_action(a, names)} {_result(ok)}" for t, a, ok in shown]
    omitted = len(memory.trajectory) - len(shown)
    text = "; ".join(entries) if entries else "none yet"
    lines.append(f"{TRAJECTORY} {text}" + (f" ({omitted} earlier not shown)." if omitted else "."))
    helper = obs.helper
    previous = (
        f"your previous action {T.describe_action(_agent_action(helper), names)} "
        f"{_result(bool(helper.last_success))}"
        if step > 0
        else "no previous action"
    )
    lines.append(f"{YOU} {_held(helper, info)}; {previous}.")
    valid = [info.action_names[a] for a in np.flatnonzero(np.asarray(obs.action_mask))]
    lines.append(f"{VALID} " + ", ".join(valid) + ".")
    lines.append(ASK)
    return "\n".join(lines)


def build_messages(
    obs: Any, info: EpisodeInfo, memory: Memory, history: int = 10, system: str | None = None
) -> list[dict[str, str]]:
    """The chat messages for one decision (`system` may be passed in, cached per episode)."""
    return [
        {"role": "system", "content": system if system is not None else system_message(info)},
        {"role": "user", "content": step_text(obs, info, memory, history)},
    ]


def as_completion_prompt(messages: list[dict[str, str]]) -> str:
    """The messages as one text prompt (for completion models such as the paper's
    gpt-3.5-turbo-instruct)."""
    return "\n\n".join(m["content"] for m in messages) + "\n"
