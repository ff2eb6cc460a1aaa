"""QPLEX: duplex dueling mixing with attention weights on the advantages (Wang et al. 2021)."""

from __future__ import annotations

import torch
from pydantic import Field
from torch.nn import functional as F

from avgm_arms.config import StrictModel
from avgm_arms.learners.base import ValueLearner
from avgm_arms.modules.mixers import QPLEXMixer


class QPLEXConfig(StrictModel):
    """QPLEX options."""

    n_heads: int = Field(4, ge=1, description="attention heads of lambda_i(s, u)")


class QPLEXLearner(ValueLearner):
    config_key = "qplex"

    def make_mixer(self):
        return QPLEXMixer(self.n, self.info.state_dim, self.n_actions, embed=self.mcfg.mixer_embed,
                          hypernet_embed=self.mcfg.hypernet_embed, n_heads=self.cfg.qplex.n_heads)

    def mix(self, mixer, chosen, max_qs, actions, states):
        one_hot = F.one_hot(actions, self.n_actions).to(chosen.dtype)
        return mixer(chosen, states, max_qs=max_qs.detach(), actions=one_hot)
