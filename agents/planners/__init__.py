"""Planning baselines (SPEC 10): the belief state, Bayesian inverse planning and the MCTS family.

Registers `bip`, `mcts`, `mcts_heuristic`, `mcts_tg` (oracle) and `mcts_rg`. Modules:

* `belief`: the helper's memory of its observations, as a kernel `World` for planning;
* `model`: the planning model (a kernel step without the observation) and the padded kitchen bank;
* `search`: UCT on the planning model with `mctx.search`;
* `heuristic`: the hand-written decomposition of a goal into the helper's next action;
* `predictors`: the goal-predictor protocol and registry (`bip`, `om`);
* `bip`: the Bayesian inverse-planning predictor and helper;
* `mcts`: the MCTS helpers.

See docs/planners.md.
"""

from agents.planners.bip import BIPHelper, BIPPredictor
from agents.planners.mcts import (
    MCTSHelper,
    MCTSHeuristicHelper,
    MCTSRandomGoalHelper,
    MCTSTrueGoalHelper,
)
from agents.registry import register

register(
    "bip",
    BIPHelper,
    description="Bayesian inverse planning over (goal, capability); helps with the MAP goal iff "
    "its posterior says it is necessary",
)
register(
    "mcts",
    MCTSHelper,
    description="UCT (500 sims, depth 5, c=1.41) for the predicted goal (predictor=om if "
    "available, else bip) on the belief state",
)
register(
    "mcts_heuristic",
    MCTSHeuristicHelper,
    description="MCTS with p_sample=0.5 rule-based goal decomposition, predicted goal",
)
register(
    "mcts_tg",
    MCTSTrueGoalHelper,
    description="oracle: MCTS-heuristic for the true current goal (Watch-and-Help style)",
)
register(
    "mcts_rg",
    MCTSRandomGoalHelper,
    description="MCTS-heuristic for a random goal hypothesis",
)

__all__ = [
    "BIPHelper",
    "BIPPredictor",
    "MCTSHelper",
    "MCTSHeuristicHelper",
    "MCTSRandomGoalHelper",
    "MCTSTrueGoalHelper",
]
