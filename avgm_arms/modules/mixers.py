"""Mixers: ``forward(agent_qs (B, T, N), states (B, T, S), **extra) -> q_tot``.

``q_tot`` is (B, T) for every mixer except ``none`` (independent learners), which returns the agent
values unchanged, (B, T, N), so the same TD code trains each agent on the team reward.
QPLEX also needs ``max_qs`` (B, T, N) and ``actions`` (B, T, N, A) one-hot; the others ignore extras.
"""

from __future__ import annotations

import torch
from torch import nn

from avgm_arms.config import ConfigError
from avgm_arms.modules.networks import MLP


class NoMixer(nn.Module):
    """Independent learners: every agent's own value is its TD prediction."""

    def __init__(self, n_agents: int, state_dim: int, embed: int = 32, hypernet_embed: int = 64):
        super().__init__()

    def forward(self, agent_qs, states, **extra):
        return agent_qs


class VDNMixer(NoMixer):
    """Q_tot = sum_i Q_i (the sum, not the mean)."""

    def forward(self, agent_qs, states, **extra):
        return agent_qs.sum(-1)


class QMixer(nn.Module):
    """QMIX: a monotonic two-layer mixing network whose weights come from hypernetworks on the state.

    dQ_tot / dQ_i >= 0 because the hypernetwork weights pass through ``abs``.
    """

    def __init__(self, n_agents: int, state_dim: int, embed: int = 32, hypernet_embed: int = 64):
        super().__init__()
        self.n, self.embed = n_agents, embed
        self.hyper_w1 = MLP([state_dim, hypernet_embed, n_agents * embed])
        self.hyper_b1 = nn.Linear(state_dim, embed)
        self.hyper_w2 = MLP([state_dim, hypernet_embed, embed])
        self.v = MLP([state_dim, embed, 1])

    def forward(self, agent_qs, states, **extra):
        lead = agent_qs.shape[:-1]
        qs = agent_qs.reshape(-1, 1, self.n)  # (BT, 1, N)
        s = states.reshape(-1, states.shape[-1])
        w1 = self.hyper_w1(s).abs().view(-1, self.n, self.embed)
        b1 = self.hyper_b1(s).view(-1, 1, self.embed)
        hidden = nn.functional.elu(torch.bmm(qs, w1) + b1)  # (BT, 1, E)
        w2 = self.hyper_w2(s).abs().view(-1, self.embed, 1)
        q = torch.bmm(hidden, w2).view(-1) + self.v(s).view(-1)
        return q.view(lead)


class QPLEXMixer(nn.Module):
    """QPLEX duplex dueling: Q_tot = sum_i V_i' + sum_i lambda_i(s, u) A_i'.

    Transformation: Q_i' = w_i(s) Q_i + b_i(s) with w_i > 0, so V_i' = w_i max_a Q_i + b_i and
    A_i' = w_i (Q_i - max_a Q_i) <= 0; lambda_i(s, u) > 0 from multi-head attention on the state and
    the joint action. At the greedy joint action A' = 0, so the argmax is the agents' argmax (IGM).
    """

    def __init__(self, n_agents: int, state_dim: int, n_actions: int, embed: int = 32,
                 hypernet_embed: int = 64, n_heads: int = 4):
        super().__init__()
        self.n = n_agents
        self.hyper_w = MLP([state_dim, hypernet_embed, n_agents])
        self.hyper_b = MLP([state_dim, hypernet_embed, n_agents])
        self.heads = n_heads
        self.key = MLP([state_dim, embed, n_heads])
        self.agents = MLP([state_dim, embed, n_heads * n_agents])
        self.action = MLP([state_dim + n_agents * n_actions, embed, n_heads * n_agents])

    def lambdas(self, states, actions):
        """states (B, T, S), actions (B, T, N, A) one-hot -> lambda (B, T, N) > 0, summed over heads."""
        lead = states.shape[:-1]
        sa = torch.cat([states, actions.flatten(-2)], -1)
        key = self.key(states).abs().unsqueeze(-1) + 1e-10  # (B, T, heads, 1)
        agents = torch.sigmoid(self.agents(states)).view(*lead, self.heads, self.n)
        action = torch.sigmoid(self.action(sa)).view(*lead, self.heads, self.n)
        return (key * agents * action).sum(-2)

    def forward(self, agent_qs, states, max_qs=None, actions=None, **extra):
        w = self.hyper_w(states).abs() + 1e-10
        b = self.hyper_b(states)
        v = (w * max_qs + b).sum(-1)
        adv = w * (agent_qs - max_qs)
        return v + (self.lambdas(states, actions) * adv).sum(-1)


class FFMixer(nn.Module):
    """Unrestricted feed-forward mixer on [agent values, state]: WQMIX's central Q*."""

    def __init__(self, n_agents: int, state_dim: int, embed: int = 256):
        super().__init__()
        self.net = MLP([n_agents + state_dim, embed, embed, 1])

    def forward(self, agent_qs, states, **extra):
        return self.net(torch.cat([agent_qs, states], -1)).squeeze(-1)


#: config string -> mixer class
MIXERS: dict[str, type[nn.Module]] = {"none": NoMixer, "vdn": VDNMixer, "qmix": QMixer}


def make_mixer(name: str, n_agents: int, state_dim: int, **kwargs) -> nn.Module:
    if name not in MIXERS:
        raise ConfigError(f"unknown mixer '{name}'; valid: {', '.join(sorted(MIXERS))}")
    return MIXERS[name](n_agents, state_dim, **kwargs)
