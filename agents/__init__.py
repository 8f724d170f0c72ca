"""Helper agents: the protocol, the registry and the built-in agents.

    from agents import make_agent, list_agents
    agent = make_agent("random", seed=0)

Importing this package registers the built-in agents: the baselines (`random`, `wait`,
`oracle_necessary`) and every module named in `BUILTIN_MODULES` that is installed.
"""

import importlib
import importlib.util

from agents.base import Helper, OracleHelper
from agents.registry import AgentSpecError, list_agents, make_agent, register

# Modules whose import registers agents (each calls `register`). Order is the listing order.
BUILTIN_MODULES = (
    "agents.baselines",  # random, wait, oracle_necessary
    "agents.planners",  # bip and the MCTS family
    "agents.llm",  # the LLM helper
    "agents.learned",  # ours and the PPO variants (models/)
)

for _name in BUILTIN_MODULES:
    if importlib.util.find_spec(_name) is not None:
        importlib.import_module(_name)

__all__ = ["AgentSpecError", "Helper", "OracleHelper", "list_agents", "make_agent", "register"]
