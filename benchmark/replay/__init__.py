"""Episode recording and replay with rerun (`benchmark run --record DIR`, `benchmark replay PATH`).

The runner calls `parse_selection(text)` once to validate `--record-episodes`, then, for each
episode the selection accepts, `open_recorder(out_dir, entry, episode, kitchen, agent_spec)` and
the recorder's `on_reset`, `on_step` and `close` hooks. See docs/replay.md.
"""

from __future__ import annotations

from typing import Any

from benchmark.replay.selection import (
    Selection,
    SelectionError,
    parse_selection,
    resolve_selection,
)

__all__ = [
    "Selection",
    "SelectionError",
    "episode_filename",
    "open_recorder",
    "parse_selection",
    "resolve_selection",
]


def open_recorder(out_dir: Any, entry: dict, episode: Any, kitchen: Any, agent_spec: str) -> Any:
    """A recorder for one episode (imports rerun only when recording is asked for)."""
    from benchmark.replay.recorder import open_recorder as _open

    return _open(out_dir, entry, episode, kitchen, agent_spec)


def episode_filename(entry: dict) -> str:
    from benchmark.replay.recorder import episode_filename as _name

    return _name(entry)
