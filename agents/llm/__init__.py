"""The LLM helper (`llm`): the paper's three-part prompt, a robust parser, the offline `stub` and
OpenAI-compatible backends, and an on-disk response cache. See docs/llm.md.

Importing this package registers `llm`; it imports no network client (the `openai` package is
loaded only when `backend=openai` is used).
"""

from agents.llm.backends import LLMBackendError, OpenAIBackend, StubBackend, make_backend
from agents.llm.cache import ResponseCache, request_key
from agents.llm.helper import LLMCacheMiss, LLMHelper
from agents.llm.parser import Parsed, parse_action
from agents.registry import register

register(
    "llm",
    LLMHelper,
    description=(
        "LLM helper, the paper's 3-part prompt; default backend 'stub' is a rule-based stand-in "
        "(no language model); backend=openai for any OpenAI-compatible endpoint"
    ),
)

__all__ = [
    "LLMBackendError",
    "LLMCacheMiss",
    "LLMHelper",
    "OpenAIBackend",
    "Parsed",
    "ResponseCache",
    "StubBackend",
    "make_backend",
    "parse_action",
    "request_key",
]
