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

    Dot-product attention: the query comes from o_i, the keys from each neighbour's relative
    features [rel_j, |rel_j|], so the weights depend on "the information of o_i" and where the others
    are, not on their actions. The attended values embed the actions, e_j = W_r rel_j + W_a a_j + b,
    and since the weights sum to one the context is computed from the weighted means
    ctx = W_r (sum_j w_j rel_j) + W_a (sum_j w_j a_j) + b, without (..., K, E) temporaries. An
    agent with no valid neighbour attends to one all-zero neighbour (ctx = b). :meth:`homogeneous`
    gives the categories for "every neighbour takes action b", for all b, from one attention pass.
    """

    def __init__(self, obs_dim: int, rel_dim: int, n_actions: int, z_dim: int = 32, embed: int = 32,
                 hidden: int = 64):
        super().__init__()
        self.n_actions, self.scale = n_actions, embed ** -0.5
        self.query = MLP([obs_dim, hidden, embed])
        self.key = nn.Linear(rel_dim + 1, embed)
        self.embed_rel = nn.Linear(rel_dim, embed)
        self.embed_act = nn.Linear(n_actions, embed, bias=False)
        self.out = MLP([embed, hidden, z_dim])

    def attention(self, obs, rel, valid):
        """Weights (..., N, K) over the valid neighbours (slot 0 when there are none), the weighted
        mean of their relative features (..., N, D) and ``any`` (..., N, 1)."""
        any_valid = valid.any(-1, keepdim=True)
        first = torch.zeros_like(valid)
        first[..., 0] = True
        slots = valid | (~any_valid & first)
        rel = rel * valid.unsqueeze(-1)
        q = self.query(obs)  # (..., N, E)
        # score_j = q . (W_k [rel_j, |rel_j|] + b_k), computed in the small relative-feature space
        feats = torch.cat([rel, rel.norm(dim=-1, keepdim=True)], -1)  # (..., N, K, D+1)
        q_k = q @ self.key.weight  # (..., N, D+1)
        score = (feats @ q_k.unsqueeze(-1)).squeeze(-1) + (q @ self.key.bias).unsqueeze(-1)
        w = torch.softmax((score * self.scale).masked_fill(~slots, float("-inf")), -1)
        rel_bar = (w.unsqueeze(-2) @ rel).squeeze(-2)
        return w, rel_bar, any_valid

    def forward(self, obs, rel, act, valid):
        """obs (..., N, O); rel (..., N, K, D); act (..., N, K) long; valid (..., N, K) bool
        -> logits (..., N, Z)."""
        w, rel_bar, _ = self.attention(obs, rel, valid)
        one_hot = F.one_hot(act, self.n_actions).to(rel.dtype) * valid.unsqueeze(-1)
        act_bar = (w.unsqueeze(-2) @ one_hot).squeeze(-2)  # (..., N, A), weighted action histogram
        return self.out(self.embed_rel(rel_bar) + self.embed_act(act_bar))

    def homogeneous(self, obs, rel, valid):
        """Logits (A, ..., N, Z) when every neighbour takes action b, for each of the A actions.

        Rows without a valid neighbour get the logits of a neighbour taking b at the agent's own
        position; callers ignore them (their category does not depend on anyone's action).
        """
        _, rel_bar, _ = self.attention(obs, rel, valid)
        first = self.out[0]
        base = first(self.embed_rel(rel_bar))  # (..., N, hidden)
        per_action = self.embed_act.weight.T @ first.weight.T  # (A, hidden): W_1 W_a e_b
        shape = (self.n_actions,) + (1,) * (base.dim() - 1) + (per_action.shape[-1],)
        return self.out[2](torch.relu_(base + per_action.view(shape)))


def straight_through(logits: torch.Tensor, generator: torch.Generator | None = None):
    """Hard one-hot with the softmax's gradient (straight-through). Returns (one_hot (..., Z), index (...)).

    With a ``generator`` the category is sampled, z ~ f(u^-), by the Gumbel-max trick (the
    gradient then flows through the Gumbel-softmax); without, it is the argmax.
    """
    if generator is not None:
        u = torch.rand(logits.shape, generator=generator).clamp_(1e-10, 1.0 - 1e-7)
        logits = logits - torch.log(-torch.log(u))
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
