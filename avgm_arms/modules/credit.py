"""Explicit credit assignment from a centralised critic: the multi-channel critic Q_tot(o, u) that QPD
and Shapley counterfactual credits share, integrated gradients along a straight path (QPD) and Monte
Carlo Shapley values of the agents' actions (Shapley), each one batched critic call.

Shapes: ... leading axes (B, T), N agents, F = O + A critic features per agent (observation and the
action's one-hot), S path points, M sampled coalitions.
"""

from __future__ import annotations

from typing import Callable

import torch
from torch import nn
from torch.nn import functional as F

from avgm_arms.modules.networks import MLP

MERGES = ("concat", "add")
RULES = ("right", "midpoint")


class MultiChannelCritic(nn.Module):
    """Q_tot(x) with x (..., N, F) each agent's [observation, onehot(action)].

    QPD's multi-channel design: one channel per agent (two ReLU layers, shared by agents of one type;
    the tasks here have one type) gives each agent's hidden features h_i; the channels are merged
    (``concat``, or ``add``) and ``system_layers`` hidden ReLU layers on the merge give Q_tot. With
    ``system_layers`` 0 and ``concat``, Q_tot = sum_i w_i . h_i(x_i) + b is additive over agents.
    """

    def __init__(self, n_agents: int, in_dim: int, embed: int = 64, merge: str = "concat", system_layers: int = 1):
        super().__init__()
        if merge not in MERGES:
            raise ValueError(f"unknown channel merge '{merge}'; valid: {', '.join(MERGES)}")
        self.merge = merge
        self.channel = nn.Sequential(MLP([in_dim, embed, embed]), nn.ReLU())
        width = embed * (n_agents if merge == "concat" else 1)
        self.system = MLP([width] + [embed] * system_layers + [1])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (..., N, F) -> Q_tot (...)."""
        return self.from_first(self.first_layer(x))

    def first_layer(self, x: torch.Tensor) -> torch.Tensor:
        """The channels' first pre-activation (..., N, E), linear in x (..., N, F)."""
        return self.channel[0][0](x)

    def from_first(self, z: torch.Tensor) -> torch.Tensor:
        """Q_tot (...) from the first pre-activation z (..., N, E): forward(x) = from_first(first_layer(x)).

        A straight path in x is a straight path in z, and sum_f dx_f dQ/dx_f = sum_e dz_e dQ/dz_e, so
        integrated gradients can be taken in z, skipping the widest layer (O + A inputs) at every path point.
        """
        h = z
        for layer in [*list(self.channel[0])[1:], self.channel[1]]:
            h = layer(h)  # (..., N, E) after the last
        h = h.flatten(-2) if self.merge == "concat" else h.sum(-2)
        return self.system(h).squeeze(-1)

    def coalition_values(self, obs: torch.Tensor, real: torch.Tensor, cf: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        """Q_tot of many coalitions at once: agent j plays ``real`` (..., N, A) where ``keep`` (..., K, N) is true,
        ``cf`` (..., N, A) elsewhere; obs (..., N, O) -> (..., K); K is any number of leading coalition axes.

        The same as :meth:`forward` on every coalition's input, without running the channels per coalition: an
        agent's channel sees one of two inputs, and the first system layer is linear in the channels, so its
        pre-activation is sum_j W_j h_j(cf) + sum_j keep_j W_j (h_j(real) - h_j(cf)), one matrix product.
        """
        first = self.system[0]
        h = self.channel(torch.stack([torch.cat([obs, real], -1), torch.cat([obs, cf], -1)]))  # (2, ..., N, E)
        if self.merge == "concat":
            z = torch.einsum("...ne,hne->...nh", h, first.weight.view(first.out_features, *h.shape[-2:]))
        else:
            z = h @ first.weight.T
        dz = z[0] - z[1]  # (..., N, H)
        lead = keep.dim() - 1 - (obs.dim() - 2)  # the coalition axes between the leading ones and N
        view = lambda t: t.reshape(*t.shape[:-2], *(1,) * lead, *t.shape[-2:])  # noqa: E731
        pre = (keep.to(dz.dtype).unsqueeze(-2) @ view(dz)).squeeze(-2) + view(z[1].sum(-2, keepdim=True)).squeeze(-2)
        pre = pre + first.bias
        for layer in list(self.system)[1:]:
            pre = layer(pre)
        return pre.squeeze(-1)


def critic_features(obs: torch.Tensor, actions: torch.Tensor | None, n_actions: int) -> torch.Tensor:
    """obs (..., N, O), actions (..., N) long or None (no action: a zero one-hot) -> x (..., N, O + A)."""
    if actions is None:
        onehot = obs.new_zeros(*obs.shape[:-1], n_actions)
    else:
        onehot = F.one_hot(actions, n_actions).to(obs.dtype)
    return torch.cat([obs, onehot], -1)


def integrated_gradients(fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, baseline: torch.Tensor,
                         steps: int, rule: str = "right") -> torch.Tensor:
    """Each agent's integrated gradient of ``fn`` along the straight path from ``baseline`` to ``x``:

        IG_i = sum_f (x_if - x'_if) * (1/S) sum_k dfn/dx_if (x' + alpha_k (x - x'))

    with alpha_k = k / S, k = 1..S (``right``, the Riemann sum of Sundararajan et al. 2017) or
    (k - 1/2) / S (``midpoint``, exact when fn is quadratic along the path). Completeness:
    sum_i IG_i -> fn(x) - fn(x') as S grows.

    fn maps (..., S, N, F) -> (..., S); x, baseline (..., N, F) -> IG (..., N). All S points in one
    call of fn and one backward pass (the IG is a target, so no graph is kept: no create_graph).
    """
    if rule not in RULES:
        raise ValueError(f"unknown Riemann rule '{rule}'; valid: {', '.join(RULES)}")
    k = torch.arange(1, steps + 1, dtype=x.dtype, device=x.device)
    alpha = (k - 0.5 if rule == "midpoint" else k) / steps  # (S,)
    delta = (x - baseline).detach().unsqueeze(-3)  # (..., 1, N, F)
    with torch.enable_grad():
        path = (baseline.detach().unsqueeze(-3) + alpha.view(steps, 1, 1) * delta).requires_grad_(True)
        (grad,) = torch.autograd.grad(fn(path).sum(), path)
    return (delta * grad).mean(-3).sum(-1)


def shapley_masks(lead: tuple[int, ...], n_agents: int, samples: int, generator: torch.Generator,
                  device: torch.device | None = None) -> torch.Tensor:
    """Monte Carlo coalitions for every agent: (..., M, N, 2, N) bool, [.., m, i, 0, j] = agent j keeps
    its action in "S plus i", [.., m, i, 1, j] in "S" (S without i).

    Sample m draws a uniform random order of the agents; S for agent i is the agents before i. This
    is the Shapley weighting, P(S) = |S|! (N - 1 - |S|)! / N!, so the mean over samples of
    Q(S + i) - Q(S) is an unbiased estimate of agent i's Shapley value.
    """
    u = torch.rand(*lead, samples, n_agents, generator=generator)  # CPU generator, then to the device
    pos = u.argsort(-1).argsort(-1).to(device)  # (..., M, N): each agent's place in the order
    before = pos.unsqueeze(-1) > pos.unsqueeze(-2)  # (..., M, N_i, N_j): j comes before i
    eye = torch.eye(n_agents, dtype=torch.bool, device=device)
    return torch.stack([before | eye, before], -2)


def shapley_values(fn: Callable[[torch.Tensor], torch.Tensor], obs: torch.Tensor, actions: torch.Tensor,
                   counterfactual: torch.Tensor, n_actions: int, keep: torch.Tensor) -> torch.Tensor:
    """Counterfactual Shapley credits phi (..., N) of the agents' actions under the critic ``fn``.

    v(S) = fn(o, u_S, c_-S): the agents in S play their actions ``actions`` (..., N), the others the
    counterfactual ``counterfactual`` (..., N) long, or -1 for "no action" (a zero one-hot).
    phi_i = mean_m [v(S_m + i) - v(S_m)] over the coalitions ``keep`` (..., M, N, 2, N) of
    :func:`shapley_masks` (or any exact enumeration with weights folded into repeats).
    fn maps (..., M, N, 2, N, F) -> (..., M, N, 2): all 2 M N coalitions in one call.
    """
    real = F.one_hot(actions, n_actions).to(obs.dtype)  # (..., N, A)
    cf = F.one_hot(counterfactual.clamp_min(0), n_actions).to(obs.dtype) * (counterfactual >= 0).unsqueeze(-1)
    if isinstance(fn, MultiChannelCritic):  # the same values without running its channels per coalition
        v = fn.coalition_values(obs, real, cf, keep)
        return (v[..., 0] - v[..., 1]).mean(-2)
    shape = keep.shape  # (..., M, N, 2, N)
    lead = (1,) * (keep.dim() - obs.dim() + 1)  # broadcast (..., N, .) over M, N_i, 2
    act = torch.where(keep.unsqueeze(-1), real.reshape(*real.shape[:-2], *lead, *real.shape[-2:]),
                      cf.reshape(*cf.shape[:-2], *lead, *cf.shape[-2:]))
    o = obs.reshape(*obs.shape[:-2], *lead, *obs.shape[-2:]).expand(*shape, obs.shape[-1])
    v = fn(torch.cat([o, act], -1))  # (..., M, N, 2)
    return (v[..., 0] - v[..., 1]).mean(-2)
