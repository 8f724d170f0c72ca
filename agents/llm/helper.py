"""The `llm` helper: prompt -> (cache | backend) -> parser -> action, with per-episode counts.

    benchmark run --agent llm                                  # the offline stub (a stand-in)
    benchmark run --agent llm --agent-arg backend=openai --agent-arg model=gpt-4o-mini
    benchmark run --agent llm --agent-arg backend=openai --agent-arg model=qwen2.5-7b \\
        --agent-arg base_url=http://localhost:8000/v1
    benchmark run --agent llm ... --agent-arg offline=true     # replay from the cache, no network

Each step the helper updates its memory of what it has observed, builds the paper's three-part
prompt (`agents.llm.prompt`), looks the request up in the response cache (`agents.llm.cache`) or
asks the backend (`agents.llm.backends`), and parses the reply (`agents.llm.parser`); anything that
is not exactly one currently valid action becomes Wait and is counted. `episode_stats()` (copied
by the runner into each record as `agent_stats`) holds the counts of the last episode.

A backend failure (after the backend's own retries) raises by default, so the runner records the
episode as failed with the one-line message — a run against an unreachable endpoint never passes
for a helper that waits; `on_error="wait"` turns it into a counted Wait instead.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from agents.base import Helper
from agents.llm import parser as R
from agents.llm import prompt as P
from agents.llm.backends import (
    BACKENDS,
    ENV_MODEL,
    STUB_MODEL,
    Backend,
    LLMBackendError,
    make_backend,
)
from agents.llm.cache import ResponseCache, request_key
from benchmark.world.public import EpisodeInfo

_COUNTERS = (
    "decisions",  # act() calls
    "backend_calls",  # replies requested from the backend (cache misses)
    "cache_hits",
    "backend_errors",
    "parse_failures",  # no action, or several different ones (ambiguous counts here too)
    "ambiguous",
    "invalid_actions",  # unknown entity, or not allowed by the action mask
    "fallback_waits",  # Waits taken because of any of the above
    "prompt_chars",  # characters of all prompts (system + user), for cost estimates
)


class LLMCacheMiss(LLMBackendError):
    """offline=true and the response cache has no entry for this prompt."""


def _flag(value: Any, what: str) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
        return value.lower() in ("true", "1", "yes")
    raise ValueError(f"{what} must be true or false, got {value!r}")


class LLMHelper(Helper):
    """LLM helper with the paper's three-part prompt. The default backend `stub` is a rule-based
    stand-in, not a language model; `backend=openai` talks to any OpenAI-compatible endpoint."""

    name = "llm"

    def __init__(
        self,
        backend: str = "stub",
        model: str | None = None,
        base_url: str | None = None,
        api_key: str | None = None,
        api: str = "chat",
        temperature: float = 0.0,
        max_tokens: int = 64,
        top_p: float | None = None,
        sample_seed: int | None = None,
        timeout: float = 30.0,
        retries: int = 2,
        check: bool = True,
        cache: bool | None = None,
        cache_dir: str | None = None,
        offline: bool = False,
        on_error: str = "raise",
        history: int = 10,
        transcript: bool = False,
    ):
        self.offline = _flag(offline, "offline")
        self.transcript = _flag(transcript, "transcript")
        if on_error not in ("raise", "wait"):
            raise ValueError(f"on_error must be 'raise' or 'wait', got {on_error!r}")
        self.on_error = on_error
        self.history = int(history)
        # The stub is free and deterministic: no cache unless asked (its entries would only go
        # stale when its rules change). A real endpoint is cached by default.
        use_cache = (backend != "stub") if cache is None else _flag(cache, "cache")
        if self.offline and not use_cache:
            raise ValueError(
                "offline=true replays from the response cache; do not pass cache=false"
            )
        self.cache = ResponseCache(cache_dir) if use_cache else None
        self.backend_name = backend
        self.api = api
        self.params: dict[str, Any] = {
            "temperature": float(temperature),
            "max_tokens": int(max_tokens),
            "top_p": top_p,
            "seed": sample_seed,
        }
        if backend not in BACKENDS:
            raise LLMBackendError(f"unknown LLM backend {backend!r}; choose stub or openai")
        if api not in ("chat", "completions"):
            raise ValueError(f"api must be 'chat' or 'completions', got {api!r}")
        if backend == "stub" and model is not None:
            raise ValueError("backend=stub takes no model (did you mean backend=openai?)")
        self.backend: Backend | None = None
        if self.offline:  # no client, no network: only the model name (part of the key)
            self.model = STUB_MODEL if backend == "stub" else model or os.environ.get(ENV_MODEL)
            if not self.model:
                raise ValueError(f"offline=true needs the model name (model=... or {ENV_MODEL})")
        else:
            kwargs: dict[str, Any] = {}
            if backend == "openai":
                kwargs = dict(
                    model=model, base_url=base_url, api_key=api_key, api=api, timeout=timeout,
                    retries=retries, check=_flag(check, "check"),
                )  # fmt: skip
            self.backend = make_backend(backend, **kwargs)
            self.model = self.backend.model
        self.episode_info: EpisodeInfo | None = None
        self._reset_counts()

    def _reset_counts(self) -> None:
        self.counts = dict.fromkeys(_COUNTERS, 0)
        self.log: list[dict[str, Any]] = []
        self.memory = P.Memory()
        self.last_messages: list[dict[str, str]] = []

    # ----------------------------------------------------------------- protocol

    def reset(self, episode_info: EpisodeInfo) -> None:
        self.episode_info = episode_info
        self.names = R.name_table(episode_info.entity_names)
        self.system = P.system_message(episode_info)
        self._reset_counts()

    def messages(self, observation: Any) -> list[dict[str, str]]:
        """The prompt for this observation (updates the memory first)."""
        assert self.episode_info is not None, "reset() first"
        self.memory.update(observation, self.episode_info)
        return P.build_messages(
            observation, self.episode_info, self.memory, self.history, system=self.system
        )

    def act(self, observation: Any) -> int:
        self.counts["decisions"] += 1
        messages = self.messages(observation)
        self.last_messages = messages
        self.counts["prompt_chars"] += sum(len(m["content"]) for m in messages)
        text = self.reply(messages)
        if text is None:  # a backend error with on_error=wait
            parsed = R.Parsed(0, "backend_error")
        else:
            parsed = R.parse_action(text, self.names, np.asarray(observation.action_mask))
        if parsed.status in (R.PARSE_FAILURE, R.AMBIGUOUS):
            self.counts["parse_failures"] += 1
            self.counts["ambiguous"] += parsed.status == R.AMBIGUOUS
        elif parsed.status == R.INVALID:
            self.counts["invalid_actions"] += 1
        if not parsed.ok:
            self.counts["fallback_waits"] += 1
        if self.transcript:
            self.log.append(
                {"step": int(observation.step), "reply": text, "status": parsed.status,
                 "action": parsed.action}
            )  # fmt: skip
        return parsed.action

    # ----------------------------------------------------------------- replies

    def reply(self, messages: list[dict[str, str]]) -> str | None:
        """The reply text: from the cache, else from the backend (stored); None on a backend
        error with on_error=wait."""
        key = request_key(self.model, self.api, messages, self.params)
        if self.cache is not None:
            hit = self.cache.get(key)
            if hit is not None:
                self.counts["cache_hits"] += 1
                return hit
        if self.backend is None:
            self.counts["backend_errors"] += 1
            raise LLMCacheMiss(
                f"offline: no cached reply of model {self.model!r} for this prompt (key "
                f"{key[:12]}) in {self.cache.path if self.cache else '(no cache)'}; run online "
                "once to fill the cache"
            )
        self.counts["backend_calls"] += 1
        try:
            text = self.backend.complete(messages, self.params)
        except LLMBackendError:
            self.counts["backend_errors"] += 1
            if self.on_error == "wait":
                return None
            raise
        if self.cache is not None:
            request = {"model": self.model, "api": self.api, "messages": messages, **self.params}
            self.cache.put(key, self.model, request, text)
        return text

    def episode_stats(self) -> dict[str, Any]:
        out: dict[str, Any] = {"backend": self.backend_name, "model": self.model, **self.counts}
        if self.transcript:
            out["transcript"] = list(self.log)
        return out
