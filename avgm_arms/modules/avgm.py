"""AVGM's parts beyond the critic and policy networks: neighbour selection, the action encoder
(attention over the visible agents' actions -> one of Z categories), the predictive reward model
and the greedy marginal contribution (paper Eqs. 10 and 12).
"""

from __future__ import annotations

from dataclasses import dataclass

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
    if kk == n - 1 and n > 1:  # everyone else fits: no distances, no sort (attention is order-free)
        idx = torch.arange(n, device=visible.device).expand(n, n)[others].view(n, n - 1)
        idx = idx.expand(*visible.shape[:-1], n - 1)
    else:
        dist = relative.norm(dim=-1).masked_fill(~cand, float("inf"))
        idx = dist.topk(kk, dim=-1, largest=False).indices  # (..., N, K), nearest first
    valid = cand.gather(-1, idx)
    return idx, valid, m


def neighbour_relative(idx: torch.Tensor, relative: torch.Tensor) -> torch.Tensor:
    """idx (..., N, K); relative (..., N, N, D) -> the neighbours' relative features (..., N, K, D)."""
    return relative.gather(-2, idx.unsqueeze(-1).expand(*idx.shape, relative.shape[-1]))


def neighbour_actions(idx: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """idx (..., N, K); actions (..., N) long -> the neighbours' actions (..., N, K)."""
    n = idx.shape[-2]
    return actions.unsqueeze(-2).expand(*idx.shape[:-2], n, actions.shape[-1]).gather(-1, idx)


@dataclass(frozen=True)
class Attended:
    """The action-independent part of the encoder for a batch of agents: attention weights
    ``w`` (..., N, K) (zero on invalid slots) and ``base`` (..., N, hidden), the first output layer's
    pre-activation from the attended relative features. The logits of any set of neighbour actions
    follow from these cheaply (:meth:`ActionEncoder.logits`)."""

    w: torch.Tensor
    base: torch.Tensor

    def __getitem__(self, key) -> "Attended":  # slice both, e.g. att[:, 1:] for the next steps
        return Attended(self.w[key], self.base[key])

    def detach(self) -> "Attended":
        return Attended(self.w.detach(), self.base.detach())


class ActionEncoder(nn.Module):
    """z_i = f(u_i^-): attention over the neighbours' (relative features, action one-hot), queried
    from agent i's own observation (not its action), to the logits of Z categories.

    Dot-product attention: the query comes from o_i, the keys from each neighbour's relative
    features [rel_j, |rel_j|], so the weights depend on "the information of o_i" and where the others
    are, not on their actions. The attended values embed the actions, e_j = W_r rel_j + W_a a_j + b,
    and since the weights sum to one the context is computed from the weighted means
    ctx = W_r (sum_j w_j rel_j) + W_a (sum_j w_j a_j) + b. An agent with no valid neighbour attends
    to one all-zero neighbour (ctx = b).

    Because the weights do not depend on the actions, :meth:`attend` runs once per batch and
    :meth:`logits` turns it into categories for the replayed actions, for the next step's greedy
    actions, and (:meth:`homogeneous`) for "every neighbour takes action b", for all b. The small
    K and D dimensions are reduced with elementwise products, not batched matmuls of tiny matrices.
    """

    def __init__(self, obs_dim: int, rel_dim: int, n_actions: int, z_dim: int = 32, embed: int = 32,
                 hidden: int = 64):
        super().__init__()
        self.n_actions, self.scale = n_actions, embed ** -0.5
        self.query = MLP([obs_dim, hidden, embed])
        self.key = nn.Linear(rel_dim + 1, embed, bias=False)
        self.embed_rel = nn.Linear(rel_dim, embed)
        self.embed_act = nn.Linear(n_actions, embed, bias=False)
        self.out = MLP([embed, hidden, z_dim])

    def attend(self, obs, rel, valid) -> Attended:
        """obs (..., N, O); rel (..., N, K, D); valid (..., N, K) bool."""
        with torch.no_grad():  # data only (positions, visibility): nothing to differentiate
            any_valid = valid.any(-1, keepdim=True)
            first = torch.zeros_like(valid)
            first[..., 0] = True
            blocked = ~(valid | (~any_valid & first))
            rel = rel * valid.unsqueeze(-1)
            feats = torch.cat([rel, rel.norm(dim=-1, keepdim=True)], -1) * self.scale  # (..., N, K, D+1)
        # score_j = q . W_k [rel_j, |rel_j|], in the small relative-feature space; a key bias would add
        # the same q . b_k to every score of a row, which the softmax ignores, so there is none
        # q W_k with the query's last layer composed with W_k (hidden -> D+1: no embed-sized query)
        last, k = self.query[2], self.key.weight
        q_k = F.linear(self.query[1](self.query[0](obs)), k.T @ last.weight, last.bias @ k)  # (..., N, D+1)
        score = (feats * q_k.unsqueeze(-2)).sum(-1).masked_fill(blocked, float("-inf"))
        w = torch.softmax(score, -1)
        rel_bar = (w.unsqueeze(-1) * rel).sum(-2)  # (..., N, D)
        # out[0](embed_rel(rel_bar)) with the two linear maps composed into one (D -> hidden)
        first, e = self.out[0], self.embed_rel
        base = F.linear(rel_bar, first.weight @ e.weight, first.weight @ e.bias + first.bias)
        return Attended(w * valid, base)

    def per_action(self) -> torch.Tensor:
        """(A, hidden): the first output layer's response to one neighbour action, W_1 W_a e_b."""
        return self.embed_act.weight.T @ self.out[0].weight.T

    def logits(self, att: Attended, act) -> torch.Tensor:
        """Logits (..., N, Z) for the neighbours' actions act (..., N, K) long."""
        # (..., N, A), the weighted action histogram sum_j w_j onehot(a_j), without the one-hots
        act_bar = att.w.new_zeros(*act.shape[:-1], self.n_actions).scatter_add(-1, act, att.w)
        h = torch.addmm(att.base.flatten(0, -2), act_bar.flatten(0, -2), self.per_action()).relu_()
        return self.out[2](h).view(*att.base.shape[:-1], -1)

    def forward(self, obs, rel, act, valid):
        """obs (..., N, O); rel (..., N, K, D); act (..., N, K) long; valid (..., N, K) bool
        -> logits (..., N, Z)."""
        return self.logits(self.attend(obs, rel, valid), act)

    def homogeneous(self, att: Attended) -> torch.Tensor:
        """Logits (..., N, A, Z) when every neighbour takes action b, for each of the A actions b.

        Rows without a valid neighbour get the logits of a neighbour taking b at the agent's own
        position; callers ignore them (their category does not depend on anyone's action).
        """
        base = att.base.unsqueeze(-2)  # (..., N, 1, hidden)
        return self.out[2](torch.relu_(base + self.per_action()))


def straight_through(logits: torch.Tensor, generator: torch.Generator | None = None):
    """Hard one-hot with the softmax's gradient (straight-through). Returns (one_hot (..., Z), index (...)).

    With a ``generator`` the category is sampled, z ~ f(u^-), by the Gumbel-max trick (the
    gradient then flows through the Gumbel-softmax); without, it is the argmax.
    """
    if generator is not None:
        u = torch.rand(logits.shape, generator=generator).clamp_(1e-10, 1.0 - 1e-7)
        logits = logits - torch.log(-torch.log(u))
    return _StraightThrough.apply(logits)


class _StraightThrough(torch.autograd.Function):
    """Forward: the argmax one-hot. Backward: the softmax's vector-Jacobian product, which is the
    gradient of ``hard + soft - soft.detach()`` without building those temporaries."""

    @staticmethod
    def forward(ctx, logits):
        soft = torch.softmax(logits, -1)
        index = logits.max(-1).indices  # the first maximum, as argmax, which is slower on CPU
        ctx.save_for_backward(soft)
        ctx.mark_non_differentiable(index)
        hard = torch.zeros_like(logits).scatter_(-1, index.unsqueeze(-1), 1.0)
        return hard, index

    @staticmethod
    def backward(ctx, grad, _):
        (soft,) = ctx.saved_tensors
        return soft * (grad - (grad * soft).sum(-1, keepdim=True))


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


def greedy_marginal(q_coll: torch.Tensor, lazy: torch.Tensor, allowed: torch.Tensor | None = None,
                    candidates: torch.Tensor | None = None):
    """Greedy marginal contribution (Eq. 10), one batched evaluation over all Z categories.

    q_coll: (..., Z, A) Q_coll(tau, z, a) for every category and action.
    lazy: (...) long, the lazy action a_l = argmax_a Q_alone(tau, a) (Eq. 9).
    The search may be restricted (searching never-emitted categories would pick optimistic values
    of untrained inputs) by ``allowed``, (Z,) or (..., Z) bool, or by ``candidates``, (..., C)
    long category indices per row (repeats are harmless); neither allows all.

    (z*, a*) = argmax_{z, a} Q_coll; phi*(a) = Q_coll(z*, a) - Q_coll(z*, a_l).
    Returns ``phi`` (..., A) and ``z_star`` (...).
    """
    a = q_coll.shape[-1]
    if candidates is not None:  # read only the candidates' rows of the table: (..., C, A)
        q_cand = q_coll.gather(-2, candidates.unsqueeze(-1).expand(*candidates.shape, a))
        pick = q_cand.amax(-1).argmax(-1, keepdim=True)  # (..., 1): max over a, then over z
        z_star = candidates.gather(-1, pick).squeeze(-1)
        q_z = q_cand.gather(-2, pick.unsqueeze(-1).expand(*pick.shape, a)).squeeze(-2)
        return marginal(q_z, lazy), z_star
    best = q_coll.amax(-1)  # (..., Z): max_a Q_coll(z, a), so the search runs over Z only
    if allowed is not None:
        best = best.masked_fill(~allowed, float("-inf"))
    z_star = best.argmax(-1)
    q_z = q_coll.gather(-2, z_star[..., None, None].expand(*z_star.shape, 1, a)).squeeze(-2)
    return marginal(q_z, lazy), z_star


def marginal(q_z: torch.Tensor, lazy: torch.Tensor) -> torch.Tensor:
    """q_z (..., A) values at one category, lazy (...) -> phi (..., A) = q_z(a) - q_z(a_l) (Eq. 8)."""
    return q_z - q_z.gather(-1, lazy.unsqueeze(-1))
