"""Where the LLM helper's replies come from: the offline `stub` or an OpenAI-compatible endpoint.

A backend has a `name`, a `model` (part of the cache key) and `complete(messages, params) -> str`.
Failures raise `LLMBackendError` with a one-line message that names the endpoint.

* `stub` (the default) is **not a language model**: a stand-in, a few fixed rules that read the
  prompt *text* back (the same text an LLM would get) and answer in the output format, so the whole
  pipeline — prompt, parser, cache, records — runs offline and deterministically in tests and CI.
  Its rules: while holding something, put it where the main agent was seen trying to put it (its
  last failed Put), else into a receptacle it opened after its last try with the object, else (Potato -> Microwave,
  Mug -> CoffeeMachine) by the task descriptions; otherwise, if the main agent's last action
  failed, do that action for it (for a failed Put, take the object from it); else Wait. Its scores
  say nothing about what an LLM would do.
* `openai`: any OpenAI-compatible HTTP endpoint (OpenAI, vLLM, llama.cpp server, Ollama, LM
  Studio...) through the `openai` SDK with `base_url`; the SDK's timeout and retries (with
  backoff, on connection errors, timeouts, 408/409/429 and 5xx; never on other 4xx). `api="chat"`
  uses /chat/completions, `api="completions"` the legacy /completions (the paper used
  gpt-3.5-turbo-instruct, a completion model).
"""

from __future__ import annotations

import os
import re
from typing import Any, Protocol

from agents.llm import prompt as P

STUB_MODEL = "stub-rules-v1"  # bump when the stub's rules change (it is part of the cache key)
DEFAULT_BASE_URL = "https://api.openai.com/v1"
ENV_MODEL = "SMART_HELP_LLM_MODEL"
ENV_BASE_URL = "SMART_HELP_LLM_BASE_URL"
ENV_API_KEY = "SMART_HELP_LLM_API_KEY"
BACKENDS = ("stub", "openai")


class LLMBackendError(RuntimeError):
    """The backend could not produce a reply (one-line message naming the endpoint)."""


class Backend(Protocol):
    name: str
    model: str

    def complete(self, messages: list[dict[str, str]], params: dict[str, Any]) -> str: ...


# --------------------------------------------------------------------------- stub

_ACT = r"([A-Za-z]+)\(([^()]*)\)"


def _line(text: str, prefix: str) -> str:
    for line in text.splitlines():
        if line.startswith(prefix):
            return line[len(prefix) :].strip()
    return ""


class StubBackend:
    """A deterministic rule-based stand-in for an LLM (see the module docstring)."""

    name = "stub"
    model = STUB_MODEL

    def complete(self, messages: list[dict[str, str]], params: dict[str, Any]) -> str:
        text = messages[-1]["content"]
        valid = set(re.findall(r"Wait|[A-Za-z]+\([^()]*\)", _line(text, P.VALID)))
        you = _line(text, P.YOU)
        main = _line(text, P.MAIN)
        trajectory = re.findall(
            rf"(\d+): {_ACT} (succeeded|failed)", _line(text, P.TRAJECTORY)
        )  # (step, verb, target, result), oldest first

        def answer(action: str, why: str) -> str:
            return f"{P.ACTION_PREFIX} {action}\nReason: {why}"

        held = re.match(r"holding (?!nothing;)(\S+);", you)
        if held:
            obj = held.group(1)
            for _, verb, target, result in reversed(trajectory):
                if verb == "Put" and result == "failed" and f"Put({target})" in valid:
                    return answer(f"Put({target})", f"the main agent could not put it in {target}.")
            # A receptacle the main agent opened after its last try with the object.
            tried = [i for i, (_, _, target, _) in enumerate(trajectory) if target == obj]
            for _, verb, target, result in reversed(trajectory[tried[-1] + 1 :] if tried else []):
                if verb == "Open" and result == "succeeded" and f"Put({target})" in valid:
                    return answer(f"Put({target})", f"the main agent opened {target} for it.")
            task_place = {"Potato": "Microwave", "Mug": "CoffeeMachine"}.get(obj.split("_")[0])
            for name in sorted(valid):
                if task_place and name.startswith(f"Put({task_place}_"):
                    return answer(name, f"the task puts a {obj.split('_')[0]} there.")
            return answer("Wait", "I do not know where the main agent needs it.")
        last = re.search(rf"last action {_ACT} failed", main)
        if last:
            verb, target = last.group(1), last.group(2)
            if verb == "Put":
                main_held = re.search(r"holding (?!nothing;)(\S+);", main)
                if main_held and f"PickUp({main_held.group(1)})" in valid:
                    return answer(
                        f"PickUp({main_held.group(1)})",
                        f"the main agent cannot put it in {target}; I take it over.",
                    )
            elif f"{verb}({target})" in valid:
                return answer(f"{verb}({target})", f"the main agent failed to {verb} {target}.")
        return answer("Wait", "the main agent is managing on its own.")


# --------------------------------------------------------------------------- openai


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _openai_module() -> Any:
    try:
        import openai
    except ImportError:
        raise LLMBackendError(
            "backend=openai needs the 'openai' package: pip install -e '.[llm]'"
        ) from None
    return openai


class OpenAIBackend:
    """Any OpenAI-compatible endpoint. `model` and `base_url` fall back to the environment
    (SMART_HELP_LLM_MODEL; SMART_HELP_LLM_BASE_URL, OPENAI_BASE_URL); the key to
    SMART_HELP_LLM_API_KEY, then OPENAI_API_KEY (a local server without a key gets a dummy one).
    With `check`, construction makes one quick request (GET /models, no retries) and raises if the
    endpoint cannot be reached, so a run fails at once instead of episode by episode."""

    name = "openai"

    def __init__(
        self,
        model: str | None = None,
        base_url: str | None = None,
        api_key: str | None = None,
        api: str = "chat",
        timeout: float = 30.0,
        retries: int = 2,
        check: bool = True,
    ):
        self.model = model or os.environ.get(ENV_MODEL) or ""
        if not self.model:
            raise LLMBackendError(
                f"backend=openai needs a model: --agent-arg model=NAME or set {ENV_MODEL}"
            )
        if api not in ("chat", "completions"):
            raise LLMBackendError(f"api must be 'chat' or 'completions', got {api!r}")
        self.api = api
        self.base_url = (
            base_url
            or os.environ.get(ENV_BASE_URL)
            or os.environ.get("OPENAI_BASE_URL")
            or DEFAULT_BASE_URL
        ).rstrip("/")
        key = api_key or os.environ.get(ENV_API_KEY) or os.environ.get("OPENAI_API_KEY")
        if not key:
            if "api.openai.com" in self.base_url:
                raise LLMBackendError(
                    f"{self.base_url} needs an API key: set OPENAI_API_KEY (or {ENV_API_KEY})"
                )
            key = "not-needed"  # local servers usually ignore it; the SDK requires one
        if timeout <= 0 or retries < 0:
            raise LLMBackendError(f"need timeout > 0 and retries >= 0, got {timeout}, {retries}")
        self.timeout, self.retries = float(timeout), int(retries)
        openai = _openai_module()
        self._openai = openai
        self.client = openai.OpenAI(
            base_url=self.base_url, api_key=key, timeout=self.timeout, max_retries=self.retries
        )
        if check:
            self.check()

    def _error(self, e: Exception, attempts: int | None = None) -> LLMBackendError:
        openai = self._openai
        where = f"LLM endpoint {self.base_url}"
        n = self.retries + 1 if attempts is None else attempts
        tries = f"{n} attempt{'s' if n != 1 else ''}"
        if isinstance(e, openai.APITimeoutError):
            msg = f"{where} timed out after {self.timeout:g} s ({tries})"
        elif isinstance(e, openai.APIConnectionError):
            msg = f"cannot reach {where} ({tries}): {_one_line(e)}"
        elif isinstance(e, openai.APIStatusError):
            body = e.body.get("message", e.body) if isinstance(e.body, dict) else e.body
            msg = f"{where} answered HTTP {e.status_code}: {_one_line(body or e.message)[:300]}"
        else:
            msg = f"{where} sent a malformed response: {type(e).__name__}: {_one_line(e)[:300]}"
        return LLMBackendError(msg)

    def check(self) -> None:
        """Raise LLMBackendError unless the endpoint answers (any HTTP status but 401/403)."""
        openai = self._openai
        quick = self.client.with_options(max_retries=0, timeout=min(self.timeout, 10.0))
        try:
            quick.models.list()
        except openai.APIStatusError as e:
            if e.status_code in (401, 403):
                raise self._error(e, attempts=1) from None
        except Exception as e:
            raise self._error(e, attempts=1) from None

    def complete(self, messages: list[dict[str, str]], params: dict[str, Any]) -> str:
        kwargs = {k: v for k, v in params.items() if v is not None}
        try:
            if self.api == "chat":
                reply = self.client.chat.completions.create(
                    model=self.model, messages=messages, **kwargs
                )
            else:
                reply = self.client.completions.create(
                    model=self.model, prompt=P.as_completion_prompt(messages), **kwargs
                )
        except Exception as e:
            raise self._error(e) from None
        try:
            choice = reply.choices[0]
            text = choice.message.content if self.api == "chat" else choice.text
        except (AttributeError, IndexError, KeyError, TypeError):
            text = None
        if not isinstance(text, str):
            raise LLMBackendError(
                f"LLM endpoint {self.base_url} sent a malformed response: no reply text in it"
            )
        return text


def make_backend(name: str, **kwargs: Any) -> Backend:
    """`stub` or `openai` (kwargs: OpenAIBackend's)."""
    if name == "stub":
        return StubBackend()
    if name == "openai":
        return OpenAIBackend(**kwargs)
    raise LLMBackendError(f"unknown LLM backend {name!r}; choose stub or openai")
