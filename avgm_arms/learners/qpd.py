"""QPD: Q-value path decomposition (Yang et al., ICML 2020).

The multi-channel critic Q_tot(x), x_t = (o_t, onehot(u_t)) per agent (:class:`CreditLearner`), is
decomposed into per-agent credits by integrated gradients along the episode's path: from x_t through
the replayed points x_{t+1}, ..., x_{L-1} to x_L = (o_L, no action), the point after the last step,
each segment integrated on ``ig_steps`` points (the authors' code: 5 per step),

  credit_i(t) = sum_{k=t}^{L-1} sum_f (x_k - x_{k+1})_{if} (1/S) sum_s dQ_tot/dx_{if}(x_{k+1} + s/S (x_k - x_{k+1}))

so that sum_i credit_i(t) = Q_tot(x_t) - Q_tot(x_L) (completeness, exactly as S grows), and Q_tot(x_L)
is trained to 0 where the episode terminated (``terminal_zero``, the authors' code), so the credits
add up to Q_tot. Each agent's Q_i(tau_i, u_i) is regressed on credit_i(t).

``path=straight``: the classic integrated gradients from a zero baseline to x_t, credit_i(t) =
IG_i(x_t; 0), summing to Q_tot(x_t) - Q_tot(0).
"""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field

from avgm_arms.learners.credit import CreditLearner, CriticConfig
from avgm_arms.modules.credit import MultiChannelCritic, integrated_gradients


class QPDConfig(CriticConfig):
    """QPD options (defaults: the paper, or the authors' code where the paper gives no number)."""

    path: Literal["trajectory", "straight"] = Field(
        "trajectory", description="integration path: along the episode from x_t to the point after its last step "
        "(the paper's path decomposition) or the straight line from a zero baseline to x_t (classic integrated gradients)")
    ig_steps: int = Field(5, ge=1, le=1000, description="integration points per path segment (trajectory: per "
                          "step; straight: in all); 5: the authors' default")
    rule: Literal["right", "midpoint"] = Field(
        "right", description="Riemann rule: gradients at s/S, s = 1..S from the baseline side, i.e. at each "
        "segment's start and S - 1 points after it (the authors' code, Sundararajan et al.), or at midpoints")
    terminal_zero: bool = Field(True, description="train Q_tot to 0 at the point after a terminated episode's "
                                "last step, the path's end (the authors' code)")


class QPDLearner(CreditLearner):
    config_key = "qpd"

    def credits(self, x, batch):
        o, critic = self.opts, self.nets["critic"]
        fn, start, base = critic, x[:, :-1], torch.zeros_like(x[:, :-1])
        if isinstance(critic, MultiChannelCritic):  # the same integral in the first layer's pre-activations
            fn, x, base = critic.from_first, critic.first_layer(x), critic.first_layer(base)
            start = x[:, :-1]
        if o.path == "straight":
            return integrated_gradients(fn, start, base, o.ig_steps, o.rule)
        # every segment x_{k+1} -> x_k at once, (B, T, N), then summed from t to the episode's end
        seg = integrated_gradients(fn, start, x[:, 1:], o.ig_steps, o.rule) * batch.mask.unsqueeze(-1)
        return seg.flip(1).cumsum(1).flip(1)

    def critic_extra_loss(self, q_tot, batch):
        if not self.opts.terminal_zero:
            return q_tot.new_zeros(())
        end = batch.mask.sum(1).long()  # (B,): index of the point after each episode's last step
        q_end = q_tot.gather(1, end.unsqueeze(1)).squeeze(1)
        done = (batch.terminated * batch.mask).sum(1).clamp(max=1.0)
        return (done * q_end ** 2).sum() / done.sum().clamp_min(1.0)
