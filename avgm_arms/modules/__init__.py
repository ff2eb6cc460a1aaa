"""Plain ``nn.Module`` building blocks: agent networks, mixers, the AVGM encoder and reward model.

Shape notation everywhere: B batch (episodes), T time, N agents, A actions, Z categories,
K neighbours, S state, O observation, D relative-feature size, H hidden size.
"""

from avgm_arms.modules.avgm import ActionEncoder, RewardModel, greedy_marginal, select_neighbours
from avgm_arms.modules.mixers import MIXERS, make_mixer
from avgm_arms.modules.networks import MLP, AgentNet

__all__ = [
    "MIXERS",
    "MLP",
    "ActionEncoder",
    "AgentNet",
    "RewardModel",
    "greedy_marginal",
    "make_mixer",
    "select_neighbours",
]
