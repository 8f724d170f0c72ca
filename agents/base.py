"""The helper-agent protocol (Habitat style): `reset(episode_info)` then `act(observation) -> int`.

A helper receives only public information: `EpisodeInfo` at reset and the helper `Observation`
(numpy arrays, see `benchmark.world.observe.Observation`) each step, and returns an index into the
action table (`benchmark.world.types`: 0 = Wait, then 6 verbs x N_SLOTS targets).

Oracle baselines set `oracle = True`; they additionally receive `HiddenInfo` (task, goals, necessity,
capability) at reset and the true world state (`benchmark.world.state.World`, numpy) each step, and
their results are marked as oracle.
"""

from __future__ import annotations

from typing import Any, ClassVar

from benchmark.world.public import EpisodeInfo, HiddenInfo


class Helper:
    """Base class for helpers. Subclasses override `act` (and `reset` if they keep memory)."""

    name: ClassVar[str] = "helper"
    description: ClassVar[str] = ""
    oracle: ClassVar[bool] = False

    def reset(self, episode_info: EpisodeInfo) -> None:
        self.episode_info = episode_info

    def act(self, observation: Any) -> int:
        raise NotImplementedError

    def beliefs(self) -> dict[str, Any] | None:
        """Optional: the agent's current beliefs (goal distribution, capability estimate)."""
        return None


class OracleHelper(Helper):
    """A helper that is given hidden information (results are marked oracle)."""

    oracle: ClassVar[bool] = True

    def reset(self, episode_info: EpisodeInfo, hidden: HiddenInfo | None = None) -> None:  # type: ignore[override]
        self.episode_info = episode_info
        self.hidden = hidden

    def act(self, observation: Any, world: Any = None) -> int:  # type: ignore[override]
        raise NotImplementedError
