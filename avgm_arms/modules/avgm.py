"""AVGM's parts beyond the critic and policy networks: neighbour selection, the action encoder
(attention over the visible agents' actions -> one of Z categories), the predictive reward model
and the greedy marginal contribution (paper Eqs. 10 and 12).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from avgm_arms.modules.networks import MLP

NEIGHBOURS = ("visible", "all", "half_visible")


def select_neighbours(visible: torch.Tensor, relative: torch.Tensor, k: int, mode: str = "visible",
                      generator: torch.Generator | None = None):
    """Pick each agent's team for the encoder: up to ``k`` nearest agents of the chosen set.

    visible: (..., N, N) bool, row i = which agents agent i sees (itself False).
    relative: (..., N, N, D) the others' positions relative to agent i (distance = norm).
    mode: ``visible`` (the paper), ``all`` (every other agent), ``half_visible`` (each visible agent
    dropped with probability 1/2, the paper's "part of visible agents" ablation).

    Returns ``idx`` (..., N, K) long indices of the neighbours, ``valid`` (..., N, K) bool and
    ``m`` (..., N) long, the team size M_i that selects Q_coll (M_i > 0) or Q_alone (Eq. 7).
    """
    n = visible.shape[-1]
    others = ~torch.eye(n, dtype=torch.bool, device=visible.device)
    if mode == "all":
        cand = others.expand_as(visible)
        m = cand.sum(-1)
    elif mode in ("visible", "half_visible"):
        cand = visible & others
        m = cand.sum(-1)
        if mode == "half_visible":
            keep = torch.rand(cand.shape, generator=generator, device=visible.device) < 0.5
            cand = cand & keep
    else:
        raise ValueError(f"unknown neighbours mode '{mode}'; valid: {', '.join(NEIGHBOURS)}")
    kk = max(1, min(k, n - 1))
    dist = relative.norm(dim=-1).masked_fill(~cand, float("inf"))
    idx = dist.topk(kk, dim=-1, largest=False).indices  # (..., N, K), nearest first
    valid = cand.gather(-1, idx)
    return idx, valid, m


def gather_neighbours(idx: torch.Tensor, relative: torch.Tensor, actions: torch.Tensor):
    """idx (..., N, K); relative (..., N, N, D); actions (..., N) -> rel (..., N, K, D), act (..., N, K)."""
    rel = relative.gather(-2, idx.unsqueeze(-1).expand(*idx.shape, relative.shape[-1]))
    lead = idx.shape[:-2]
    n, k = idx.shape[-2:]
    act = actions.unsqueeze(-2).expand(*lead, n, actions.shape[-1]).gather(-1, idx)
    return rel, act


class ActionEncoder(nn.Module):
    """z_i = f(u_i^-): attention over the neighbours' (relative features, action one-hot), queried
    from agent i's own observation (not its action), to the logits of Z categories.

    The attention weights come from agent i's observation and each neighbour's relative features
    ("the weight of each a_j ... according to the information of o_i"); the attended values embed
    the neighbours' actions: e_j = W_rel rel_j + W_act[a_j] + b. An agent with no valid neighbour
    attends to one all-zero neighbour (e = b). Because the weights do not depend on the actions,
    :meth:`homogeneous` gets the categories for "every neighbour takes action b", for all b, from
    one attention pass.
    """

    def __init__(self, obs_dim: int, rel_dim: int, n_actions: int, z_dim: int = 32, embed: int = 32,
                 hidden: int = 64):
        super().__init__()
        self.n_actions = n_actions
        self.query = nn.Linear(obs_dim, hidden)
        self.embed_rel = nn.Linear(rel_dim, embed)
        self.embed_act = nn.Embedding(n_actions, embed)
        self.score_q = nn.Linear(hidden, embed)
        self.score_r = nn.Linear(rel_dim, embed, bias=False)
        self.score_out = nn.Linear(embed, 1)
        self.out = MLP([embed, hidden, z_dim])

    def attention(self, obs, rel, valid):
        """Weights (..., N, K) over the valid neighbours, slot 0 standing in when there are none,
        and ``any`` (..., N, 1): whether the agent has a valid neighbour."""
        any_valid = valid.any(-1, keepdim=True)
        first = torch.zeros_like(valid)
        first[..., 0] = True
        slots = valid | (~any_valid & first)
        rel = rel * valid.unsqueeze(-1)
        q = torch.relu(self.query(obs))  # (..., N, hidden)
        score = self.score_out(torch.relu(self.score_q(q).unsqueeze(-2) + self.score_r(rel))).squeeze(-1)
        w = torch.softmax(score.masked_fill(~slots, float("-inf")), -1)
        return w, rel, any_valid

    def forward(self, obs, rel, act, valid):
        """obs (..., N, O); rel (..., N, K, D); act (..., N, K) long; valid (..., N, K) bool
        -> logits (..., N, Z)."""
        w, rel, any_valid = self.attention(obs, rel, valid)
        e = self.embed_rel(rel) + self.embed_act(act) * valid.unsqueeze(-1)  # (..., N, K, E)
        ctx = (w.unsqueeze(-1) * e).sum(-2)
        return self.out(torch.relu(ctx))

    def homogeneous(self, obs, rel, valid):
        """Logits (A, ..., N, Z) when every neighbour takes action b, for each of the A actions."""
        w, rel, any_valid = self.attention(obs, rel, valid)
        base = (w.unsqueeze(-1) * self.embed_rel(rel)).sum(-2)  # (..., N, E)
        act = self.embed_act.weight.view(self.n_actions, *([1] * (base.dim() - 1)), -1)
        ctx = base + act * any_valid  # the weights sum to one over the valid neighbours
        return self.out(torch.relu(ctx))


def straight_through(logits: torch.Tensor):
    """Hard one-hot of the argmax with the softmax's gradient. Returns (one_hot (..., Z), index (...))."""
    soft = torch.softmax(logits, -1)
    index = logits.argmax(-1)
    hard = F.one_hot(index, logits.shape[-1]).to(soft.dtype)
    return hard + soft - soft.detach(), index


class RewardModel(nn.Module):
    """p_r(o_i, z_i, a_i): agent i's share of the team reward (Eq. 12: sum_i p_r = r_t)."""

    def __init__(self, obs_dim: int, z_dim: int, n_actions: int, hidden: int = 64):
        super().__init__()
        self.n_actions = n_actions
        self.net = MLP([obs_dim + z_dim + n_actions, hidden, hidden, hidden // 2, 1])

    def forward(self, obs, z, actions):
        """obs (..., N, O); z (..., N, Z) one-hot; actions (..., N) long -> (..., N)."""
        a = F.one_hot(actions, self.n_actions).to(obs.dtype)
        return self.net(torch.cat([obs, z, a], -1)).squeeze(-1)


def greedy_marginal(q_coll: torch.Tensor, lazy: torch.Tensor, allowed: torch.Tensor | None = None):
    """Greedy marginal contribution (Eq. 10), one batched evaluation over all Z categories.

    q_coll: (..., Z, A) Q_coll(tau, z, a) for every category and action.
    lazy: (...) long, the lazy action a_l = argmax_a Q_alone(tau, a) (Eq. 9).
    allowed: (Z,) or (..., Z) bool, categories the encoder emits (searching never-emitted ones
    would pick optimistic values of untrained inputs); None allows all.

    (z*, a*) = argmax_{z, a} Q_coll; phi*(a) = Q_coll(z*, a) - Q_coll(z*, a_l).
    Returns ``phi`` (..., A) and ``z_star`` (...).
    """
    z, a = q_coll.shape[-2:]
    scores = q_coll if allowed is None else q_coll.masked_fill(~allowed.unsqueeze(-1), float("-inf"))
    z_star = scores.flatten(-2).argmax(-1) // a
    q_z = q_coll.gather(-2, z_star[..., None, None].expand(*z_star.shape, 1, a)).squeeze(-2)
    return marginal(q_z, lazy), z_star


def marginal(q_z: torch.Tensor, lazy: torch.Tensor) -> torch.Tensor:
    """q_z (..., A) values at one category, lazy (...) -> phi (..., A) = q_z(a) - q_z(a_l) (Eq. 8)."""
    return q_z - q_z.gather(-1, lazy.unsqueeze(-1))
