"""Helper agents: the protocol, the registry and the built-in baselines.

    from agents import make_agent, list_agents
    agent = make_agent("random", seed=0)

Importing this package registers the baselines (`random`, `wait`, `oracle_necessary`).
"""

from agents import baselines as _baselines  # noqa: F401  (registers the baselines)
from agents.base import Helper, OracleHelper
from agents.registry import AgentSpecError, list_agents, make_agent, register

__all__ = ["AgentSpecError", "Helper", "OracleHelper", "list_agents", "make_agent", "register"]
