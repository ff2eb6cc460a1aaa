"""Weighted QMIX (Rashid et al. 2020): OW-QMIX and CW-QMIX.

An unrestricted central critic Q* (its own agent network and a feed-forward mixer on the state) is
trained on y = r + gamma Q*(s', u'*) with u'* the greedy joint action of the QMIX agents. QMIX is
trained on the same y with the weighted loss w(s, u) (Q_tot - y)^2: w = 1 where the QMIX estimate is
too low (OW: Q_tot < y) or where the action is the greedy one or better than it (CW:
u = u* or y > Q*(s, u*)); alpha elsewhere.
"""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field

from avgm_arms.config import StrictModel
from avgm_arms.learners.base import ValueLearner
from avgm_arms.modules.mixers import FFMixer


class WQMIXConfig(StrictModel):
    """Weighted QMIX options."""

    alpha: float = Field(0.1, gt=0, le=1, description="weight of the down-weighted joint actions")
    central_embed: int = Field(256, ge=1, description="hidden size of the central Q* mixer")
    central_loss: float = Field(1.0, ge=0, description="weight of Q*'s TD loss")


class WQMIXLearner(ValueLearner):
    config_key = "wqmix"
    weighting: Literal["ow", "cw"] = "ow"
    loss_names = ("td_loss", "central_loss", "weight", "grad_norm")

    def build(self) -> None:
        self.nets["agent"] = self.agent_net(self.n_actions)
        self.nets["mixer"] = self.make_mixer()
        self.nets["central_agent"] = self.agent_net(self.n_actions)
        self.nets["central_mixer"] = FFMixer(self.n, self.info.state_dim, self.cfg.wqmix.central_embed)
        self.add_targets("agent", "mixer", "central_agent", "central_mixer")
        self.actor = self.nets["agent"]
        self.add_optimiser("td", "agent", "mixer", "central_agent", "central_mixer")

    def losses(self, batch):
        w_cfg = self.cfg.wqmix
        x = self.agent_inputs(batch.obs)
        q, _ = self.nets["agent"](x)  # (B, T+1, N, A)
        cq, _ = self.nets["central_agent"](x)
        states, a = batch.state, batch.actions
        with torch.no_grad():
            greedy = q.argmax(-1)  # decentralised greedy joint action, (B, T+1, N)
            tcq, _ = self.nets["target_central_agent"](x)
            next_star = self.nets["target_central_mixer"](self.gather(tcq[:, 1:], greedy[:, 1:]), states[:, 1:])
            y = self.td_target(batch, next_star)
        q_tot = self.nets["mixer"](self.gather(q[:, :-1], a), states[:, :-1])
        q_star = self.nets["central_mixer"](self.gather(cq[:, :-1], a), states[:, :-1])
        central = self.masked_mean((q_star - y) ** 2, batch.mask)
        with torch.no_grad():
            ones = torch.ones_like(y)
            if self.weighting == "ow":
                better = q_tot < y
            else:
                is_greedy = (a == greedy[:, :-1]).all(-1)
                star_greedy = self.nets["central_mixer"](self.gather(cq[:, :-1], greedy[:, :-1]), states[:, :-1])
                better = is_greedy | (y > star_greedy)
            w = torch.where(better, ones, w_cfg.alpha * ones)
        td = self.masked_mean(w * (q_tot - y) ** 2, batch.mask)
        loss = td + w_cfg.central_loss * central
        return {
            "td_loss": td.item(),
            "central_loss": central.item(),
            "weight": self.masked_mean(w, batch.mask).item(),
            "grad_norm": self.step("td", loss),
        }


class OWQMIXLearner(WQMIXLearner):
    weighting = "ow"


class CWQMIXLearner(WQMIXLearner):
    weighting = "cw"
