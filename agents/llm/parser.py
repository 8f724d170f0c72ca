"""Turns an LLM reply into an action index, robustly, and says why when it cannot.

Accepted: the requested `Action: PickUp(Potato_0)` and reasonable variants — any case, extra
whitespace, quotes or backticks, markdown bold, a code fence, JSON such as
`{"action": "PickUp(Potato_0)"}`, `Pick up (potato 0)`, `toggle_on(Microwave_0)`, the action on the
line after `Action:`, a bare action on the first line, and trailing explanations. Without an
`Action:` marker and without an action at the start of the first line, the whole reply is scanned
for actions written with parentheses (and `Wait` alone on a line).

Outcomes (`Parsed.status`); every one but `ok` becomes Wait (action 0):
* `ok`: exactly one distinct action, naming a known entity, allowed by the observation's mask.
* `parse_failure`: no action found (empty reply, prose only, a verb without its target).
* `ambiguous`: several different actions (e.g. two `Action:` lines that disagree).
* `invalid`: a well-formed action that names no entity of this kitchen, or that the current
  `action_mask` rules out.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence

import numpy as np

from benchmark.world import types as T

OK, PARSE_FAILURE, AMBIGUOUS, INVALID = "ok", "parse_failure", "ambiguous", "invalid"

_VERB_KEYS = {
    "wait": T.WAIT,
    "pickup": T.PICKUP,
    "put": T.PUT,
    "open": T.OPEN,
    "close": T.CLOSE,
    "toggleon": T.TOGGLE_ON,
    "toggleoff": T.TOGGLE_OFF,
}
_SEP = r"[\s_-]*"
_VERB = rf"(?:wait|pick{_SEP}up|put|open|close|toggle{_SEP}on|toggle{_SEP}off)"
_QUOTES = "\"'`*"
# verb, then an argument in parentheses, or a bare entity name like Potato_0 / potato 0.
_ACTION = re.compile(
    rf"\b(?P<verb>{_VERB})\b\s*(?:\(\s*(?P<arg>[^()\n]*?)\s*\)|(?P<bare>[A-Za-z]+[\s_]?\d+\b))?",
    re.IGNORECASE,
)
_PAREN_ACTION = re.compile(rf"\b(?P<verb>{_VERB})\s*\(\s*(?P<arg>[^()\n]*?)\s*\)", re.IGNORECASE)
_MARKER = re.compile(r"\baction\b[\"'`*\s]*[:=][\"'`*\s]*(?P<rest>[^\n]*)", re.IGNORECASE)
_FENCE = re.compile(r"```[A-Za-z0-9_-]*")


@dataclasses.dataclass(frozen=True)
class Parsed:
    action: int  # the action to take (0 = Wait unless status is ok)
    status: str
    detail: str = ""  # what was read, or why it was rejected

    @property
    def ok(self) -> bool:
        return self.status == OK


def name_key(text: str) -> str:
    """Normalised entity name: 'Potato_0', 'potato 0', '"Potato0"' -> 'potato0'."""
    return re.sub(r"[^a-z0-9]", "", text.lower())


def name_table(entity_names: Sequence[str]) -> dict[str, int]:
    """name_key -> slot for the kitchen's entities."""
    return {name_key(n): s for s, n in enumerate(entity_names) if n}


def _resolve(verb_text: str, arg: str | None, names: dict[str, int]) -> tuple[str, int | str]:
    """('ok', action index) | ('parse_failure', why) | ('invalid', why) for one expression."""
    verb = _VERB_KEYS[re.sub(r"[^a-z]", "", verb_text.lower())]
    if verb == T.WAIT:
        return OK, 0
    arg = (arg or "").strip().strip(_QUOTES).strip()
    if not arg:
        return PARSE_FAILURE, f"{T.VERBS[verb]} without a target"
    slot = names.get(name_key(arg))
    if slot is None:
        return INVALID, f"unknown entity {arg!r}"
    return OK, T.action_index(verb, slot)


def _first_action(text: str, names: dict[str, int], at_start: bool = False):
    """The first action expression in `text` (optionally only at its start), resolved."""
    body = text.strip().lstrip("-*>#•0123456789.) \t").strip(_QUOTES + " ")
    if at_start:
        m = _ACTION.match(body)
    else:  # prefer an action with its target, then Wait, then a verb alone (a failure)
        matches = list(_ACTION.finditer(body))
        targeted = [x for x in matches if x.group("arg") is not None or x.group("bare")]
        waits = [x for x in matches if name_key(x.group("verb")) == "wait"]
        m = (targeted or waits or matches or [None])[0]
    if m is None:
        return None
    return _resolve(m.group("verb"), m.group("arg") or m.group("bare"), names)


def _decide(found: list[tuple[str, int | str]], mask: np.ndarray) -> Parsed:
    if not found:
        return Parsed(0, PARSE_FAILURE, "no action found")
    bad = [what for status, what in found if status != OK]
    actions = sorted({int(a) for status, a in found if status == OK})
    if len(actions) + len(set(bad)) > 1:
        return Parsed(0, AMBIGUOUS, f"{len(actions) + len(set(bad))} different actions")
    if bad:
        status = next(s for s, _ in found if s != OK)
        return Parsed(0, status, str(bad[0]))
    action = actions[0]
    if not bool(mask[action]):
        return Parsed(0, INVALID, f"action {action} is not valid now")
    return Parsed(action, OK, str(action))


def parse_action(text: str | None, names: dict[str, int], mask: np.ndarray) -> Parsed:
    """Parse a reply. `names` from `name_table(info.entity_names)`; `mask` the observation's
    `action_mask`. Never raises on any text."""
    if not text or not text.strip():
        return Parsed(0, PARSE_FAILURE, "empty reply")
    text = _FENCE.sub("\n", text)
    lines = text.splitlines()
    found = []
    # 1. `Action:` markers: the action after each (or on the next non-empty line).
    for m in _MARKER.finditer(text):
        rest = m.group("rest")
        if not rest.strip(_QUOTES + " {}\t"):
            after = text[m.end() :].strip().splitlines()
            rest = after[0] if after else ""
        hit = _first_action(rest, names)
        if hit is not None:
            found.append(hit)
    if found:
        return _decide(found, mask)
    # 2. An action at the start of the first non-empty line (a trailing explanation is ignored).
    first = next((line for line in lines if line.strip()), "")
    hit = _first_action(first, names, at_start=True)
    if hit is not None:
        return _decide([hit], mask)
    # 3. Anywhere: actions written with parentheses, and Wait alone on a line.
    found = [_resolve(m.group("verb"), m.group("arg"), names) for m in _PAREN_ACTION.finditer(text)]
    found += [
        (OK, 0) for line in lines if re.fullmatch(r"[\W_]*wait[\W_]*", line.strip(), re.IGNORECASE)
    ]
    return _decide(found, mask)
