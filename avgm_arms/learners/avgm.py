"""AVGM: adaptive value decomposition with greedy marginal contribution (the paper's Method section).

Networks (parameters shared across agents):
  critic   one trunk with two heads: Q_alone(tau_i, a) (``critic``) and Q_coll(tau_i, z, a) for
           every category z at once (``coll_head``: Z x A values, so the z* search is one batched
           evaluation)
  mixer    QMIX mixer over Q_c (Eq. 7: Q_coll at the encoder's z_i when M_i > 0, else Q_alone)
  policy   Q_p(tau_i, a), the only network used to act (decentralised execution)
  encoder  attention over the neighbours' (relative features, actions) -> z_i (straight-through
           one-hot), trained with the reward model p_r only (Eq. 12)

Losses per update (three RMSprop optimisers: critic + mixer, policy, encoder + reward model):
  L_e  (sum_i p_r(o_i, z_i, a_i) - r_t)^2                                        (Eq. 12)
  L_TD (Q_tot(s, u) - y)^2, y = r + gamma Q_tot^-(s', max_a Q_c^-(tau', z', a))  (Eq. 6)
       + an independent TD loss on Q_alone where M_i > 0, so that Q_alone is trained on every
       transition (through Q_tot where M_i = 0) and the lazy action a_l = argmax Q_alone is
       meaningful even when agents always see each other
  L_p  (Q_p(tau, a) - phi*(tau, a))^2 where M_i > 0, (Q_p - Q_alone)^2 where M_i = 0  (Eq. 11)
       phi*(a) = Q_coll(z*, a) - Q_coll(z*, a_l), (z*, a*) = argmax_{z, a} Q_coll    (Eq. 10)

Ablations (``avgm`` config section): ``credit`` greedy | actual (phi with the replayed z) | none
(Q_coll(z*, a) directly), ``z_dim``, ``neighbours`` visible | all | half_visible.
"""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field

from avgm_arms.config import StrictModel
from avgm_arms.learners.base import Learner
from avgm_arms.modules import ActionEncoder, RewardModel, greedy_marginal, make_mixer, select_neighbours
from avgm_arms.modules.avgm import Attended, marginal, neighbour_actions, neighbour_relative, straight_through


class AVGMConfig(StrictModel):
    """AVGM options (defaults from the paper's appendix where it gives them)."""

    credit: Literal["greedy", "actual", "none"] = Field(
        "greedy", description="policy target: greedy marginal contribution (paper), actual "
        "(replayed z), none (Q_coll(z*, a))")
    z_dim: int = Field(32, ge=1, description="Z, the number of action categories")
    neighbours: Literal["visible", "all", "half_visible"] = Field(
        "visible", description="whose actions the encoder sees")
    max_neighbours: int = Field(4, ge=1, description="K nearest neighbours the encoder attends to")
    encoder_embed: int = Field(32, ge=1, description="attention embedding size")
    target_z: Literal["greedy", "replayed"] = Field(
        "greedy", description="z' in the TD target from the others' greedy Q_p actions or the "
        "replayed next actions")
    policy_actions: Literal["taken", "all"] = Field(
        "taken", description="Eq. 11 on the taken action (paper) or on every action")
    z_search: Literal["observed", "usage"] = Field(
        "observed", description="categories z* may take: those the encoder emits for this "
        "observation when the neighbours all take one same action (A candidates) or the replayed "
        "ones (observed), or every category emitted recently anywhere (usage)")
    sample_z: bool = Field(False, description="train the encoder on sampled categories z ~ f(u^-) "
                           "(Gumbel straight-through) instead of the argmax (straight-through, as the "
                           "reference code); the critic always gets the argmax")
    alone_td: Literal["team", "all", "off"] = Field(
        "team", description="independent TD loss on Q_alone (team reward) where M_i > 0, so that "
        "Q_alone is trained on every transition (the mixed TD trains it where M_i = 0); all: on every "
        "row, competing there with the mixed TD; off: the mixed TD only (the reference code)")
    coll_td: bool = Field(
        True, description="also an independent TD loss on Q_coll(z, a) (team reward) where M_i > 0: "
        "it pins Q_coll to the value of a_i when the others act as z says, the scale the z* search "
        "compares across categories (the mixed TD alone fixes it only up to the mixer); false: the paper")
    z_usage_decay: float = Field(0.99, gt=0, lt=1, description="EMA decay of category usage")
    z_min_usage: float = Field(1e-3, ge=0, description="categories used less are left out of z*")


class AVGMLearner(Learner):
    config_key = "avgm"
    loss_names = ("td_loss", "alone_loss", "coll_loss", "policy_loss", "encoder_loss", "z_used", "coop_phi",
                  "grad_norm")

    def build(self) -> None:
        c = self.cfg.avgm
        self.z = c.z_dim
        self.nets["critic"] = self.agent_net(self.n_actions)  # Q_alone head on the shared trunk
        self.nets["coll_head"] = torch.nn.Linear(self.nets["critic"].feature_dim, self.z * self.n_actions)
        self.nets["mixer"] = make_mixer("qmix", self.n, self.info.state_dim, embed=self.mcfg.mixer_embed,
                                        hypernet_embed=self.mcfg.hypernet_embed)
        self.nets["policy"] = self.agent_net(self.n_actions)
        self.nets["encoder"] = ActionEncoder(self.in_dim, self.info.rel_dim, self.n_actions, self.z,
                                             c.encoder_embed, self.mcfg.hidden)
        self.nets["reward_model"] = RewardModel(self.in_dim, self.z, self.n_actions, self.mcfg.hidden)
        self.add_targets("critic", "coll_head", "mixer")
        self.actor = self.nets["policy"]
        self.add_optimiser("critic", "critic", "coll_head", "mixer")
        self.add_optimiser("policy", "policy")
        self.add_optimiser("encoder", "encoder", "reward_model")
        self.z_usage = torch.zeros(self.z)  # EMA of how often each category is emitted
        self.usage_steps = 0  # for the EMA's bias correction

    # -- pieces -----------------------------------------------------------------------------------
    def critic_values(self, prefix: str, x: torch.Tensor):
        """x (B, T, N, I) -> Q_coll (B, T, N, Z, A), Q_alone (B, T, N, A); prefix "" or "target_"."""
        feat, _ = self.nets[prefix + "critic"].features(x)
        coll = self.nets[prefix + "coll_head"](feat).unflatten(-1, (self.z, self.n_actions))
        return coll, self.nets[prefix + "critic"].out(feat)

    def coll_at(self, feat: torch.Tensor, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """Q_coll(tau, z, a) for one (z, a) per row: feat (..., F), z and a (...) long -> (...).

        Reads only the head's rows z * A + a, so the TD gradient does not span all Z x A outputs
        (index_select: its backward is an index_add, cheaper than the dense head's)."""
        head = self.nets["coll_head"]
        row = (z * self.n_actions + a).flatten()
        w = head.weight.index_select(0, row).view(*feat.shape)
        return (w * feat).sum(-1) + head.bias.index_select(0, row).view(z.shape)

    @staticmethod
    def at_z(q_coll: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """q_coll (..., Z, A), z (...) long -> (..., A)."""
        return q_coll.gather(-2, z[..., None, None].expand(*z.shape, 1, q_coll.shape[-1])).squeeze(-2)

    def attend(self, x, idx, valid, relative) -> Attended:
        """The encoder's attention for agents' inputs x (B, T, N, I) over their chosen neighbours."""
        return self.nets["encoder"].attend(x, neighbour_relative(idx, relative), valid)

    def encode(self, x, idx, valid, relative, actions):
        """Categories of the neighbours' actions: logits (B, T, N, Z) for agents' inputs x (B, T, N, I)."""
        return self.nets["encoder"].logits(self.attend(x, idx, valid, relative), neighbour_actions(idx, actions))

    def categories(self, logits: torch.Tensor):
        """The encoder's categories for logits (..., Z): the straight-through one-hot (..., Z) the
        reward model trains on, and the index (...) the critic sees. With ``sample_z`` the one-hot
        is a Gumbel sample z ~ f(u^-), but the critic still sees the argmax."""
        z_st, z_idx = straight_through(logits, self.generator if self.cfg.avgm.sample_z else None)
        if self.cfg.avgm.sample_z:
            z_idx = logits.detach().max(-1).indices
        return z_st, z_idx

    @torch.no_grad()
    def observed_categories(self, att: Attended, valid, z_replayed) -> torch.Tensor:
        """(B, T, N, A + 1) long: the categories the encoder emits for each agent's observation when
        every neighbour takes one same action b (all b at once), then the replayed one (z_replayed
        (B, T, N)). With one neighbour that is every category it can emit there. An agent without
        neighbours has one category whatever the others do: the replayed one, repeated.

        att: the encoder's attention for these agents; valid (B, T, N, K) their chosen neighbours.
        """
        z = self.nets["encoder"].homogeneous(att).max(-1).indices  # (B, T, N, A)
        z = torch.where(valid.any(-1, keepdim=True), z, z_replayed.unsqueeze(-1))
        return torch.cat([z, z_replayed.unsqueeze(-1)], -1)

    def allowed(self) -> torch.Tensor:
        """(Z,) bool: the categories the encoder has recently emitted (all before the first update)."""
        if self.usage_steps == 0:
            return torch.ones(self.z, dtype=torch.bool)
        usage = self.z_usage / (1 - self.cfg.avgm.z_usage_decay ** self.usage_steps)
        ok = usage > self.cfg.avgm.z_min_usage
        return ok if ok.any() else torch.ones_like(ok)

    @torch.no_grad()
    def explain(self, obs: torch.Tensor, hidden: torch.Tensor | None, visible: torch.Tensor | None = None,
                relative: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """AVGM's credit assignment for obs (E, N, O), for recordings: ``q_p`` (E, N, A) the executed
        policy, ``phi`` (E, N, A) the greedy marginal contribution phi*(a) and ``z`` (E, N) its z*.

        With the env's ``visible`` (E, N, N) and ``relative`` (E, N, N, D), z* is searched as in
        training (``z_search=observed``): over the categories the encoder emits for this observation
        when the neighbours all take one same action (no neighbour actions exist before acting);
        without them, over the categories emitted recently. Nothing here draws from a random
        generator (``half_visible`` is taken as ``visible``).
        """
        c = self.cfg.avgm
        x = self.agent_inputs(obs).unsqueeze(1)  # (E, 1, N, I)
        coll, alone = self.critic_values("", x)
        lazy = alone.argmax(-1)
        if visible is None or relative is None or c.z_search == "usage":
            phi, z_star = greedy_marginal(coll, lazy, self.allowed())
        else:
            vis, rel = visible.unsqueeze(1), relative.unsqueeze(1)
            mode = "all" if c.neighbours == "all" else "visible"
            idx, valid, _ = select_neighbours(vis, rel, c.max_neighbours, mode)
            att = self.attend(x, idx, valid, rel)
            alone_z = self.nets["encoder"].logits(att, torch.zeros_like(idx)).argmax(-1)  # nobody seen
            phi, z_star = greedy_marginal(coll, lazy, candidates=self.observed_categories(att, valid, alone_z))
        q_p, _ = self.nets["policy"](x, hidden)
        return {"q_p": q_p[:, 0], "phi": phi[:, 0], "z": z_star[:, 0]}

    # -- update -------------------------------------------------------------------------------------
    def losses(self, batch):
        c = self.cfg.avgm
        x = self.agent_inputs(batch.obs)  # (B, T+1, N, I)
        a, mask = batch.actions, batch.mask  # (B, T, N), (B, T)
        idx, valid, m = select_neighbours(batch.visible, batch.relative, c.max_neighbours, c.neighbours,
                                          self.generator)
        team = m > 0  # (B, T+1, N): M_i > 0 selects Q_coll (Eq. 7)
        encoder = self.nets["encoder"]
        # the attention does not depend on actions: one pass serves the replayed, next and
        # homogeneous actions below
        att = self.attend(x, idx, valid, batch.relative)

        # encoder + predictive reward model (Eq. 12), masked over padding
        logits = encoder.logits(att[:, :-1], neighbour_actions(idx[:, :-1], a))  # (B, T, N, Z)
        z_st, z_idx = self.categories(logits)
        p_r = self.nets["reward_model"](x[:, :-1], z_st, a)  # (B, T, N)
        enc_loss = self.masked_mean((p_r.sum(-1) - batch.reward) ** 2, mask)

        # critic: Q_c -> QMIX -> TD (Eq. 6, 7); z enters without gradient
        feat, _ = self.nets["critic"].features(x[:, :-1])  # (B, T, N, F)
        alone_t = self.nets["critic"].out(feat)  # (B, T, N, A)
        with torch.no_grad():  # every category at once, for the z* search (Eq. 10)
            coll_t = self.nets["coll_head"](feat).unflatten(-1, (self.z, self.n_actions))  # (B, T, N, Z, A)
        q_alone = self.gather(alone_t, a)
        q_coll = self.coll_at(feat, z_idx, a)
        q_c = torch.where(team[:, :-1], q_coll, q_alone)
        q_tot = self.nets["mixer"](q_c, batch.state[:, :-1])
        qp_all, _ = self.nets["policy"](x)  # (B, T+1, N, A)
        with torch.no_grad():
            greedy_next = qp_all[:, 1:].argmax(-1)
            if c.target_z == "replayed":  # the replayed a_{t+1}; the greedy action after the last step
                a_next = torch.cat([a[:, 1:], greedy_next[:, -1:]], 1)
            else:
                a_next = greedy_next
            z_next = encoder.logits(att[:, 1:].detach(), neighbour_actions(idx[:, 1:], a_next)).max(-1).indices
            t_coll, t_alone = self.critic_values("target_", x)  # whole sequence: a GRU needs it
            t_alone_max = t_alone[:, 1:].amax(-1)  # (B, T, N)
            t_coll_max = self.at_z(t_coll[:, 1:], z_next).amax(-1)
            next_c = torch.where(team[:, 1:], t_coll_max, t_alone_max)
            y = self.td_target(batch, self.nets["target_mixer"](next_c, batch.state[:, 1:]))
            y_alone = self.td_target(batch, t_alone_max)
            y_coll = self.td_target(batch, next_c)  # per agent, the team reward
        td_loss = self.masked_mean((q_tot - y) ** 2, mask)
        alone_rows = mask.unsqueeze(-1) * (team[:, :-1] if c.alone_td == "team" else 1.0)
        alone_loss = self.masked_mean((q_alone - y_alone) ** 2, alone_rows)
        critic_loss = td_loss + alone_loss if c.alone_td != "off" else td_loss
        team_rows = mask.unsqueeze(-1) * team[:, :-1]
        coll_loss = self.masked_mean((q_coll - y_coll) ** 2, team_rows)
        if c.coll_td:
            critic_loss = critic_loss + coll_loss

        # policy (Eq. 9-11): targets from the current critic, no gradient into it
        with torch.no_grad():
            alone_d = alone_t.detach()  # the policy's target where M_i = 0
            lazy = alone_d.argmax(-1)  # a_l (Eq. 9)
            if c.credit == "actual":
                phi = marginal(self.at_z(coll_t, z_idx), lazy)
            else:
                if c.z_search == "observed":
                    cand = self.observed_categories(att[:, :-1].detach(), valid[:, :-1], z_idx)
                    phi, z_star = greedy_marginal(coll_t, lazy, candidates=cand)
                else:
                    phi, z_star = greedy_marginal(coll_t, lazy, self.allowed())
                if c.credit == "none":
                    phi = self.at_z(coll_t, z_star)
            target_p = torch.where(team[:, :-1].unsqueeze(-1), phi, alone_d)  # (B, T, N, A)
        qp = qp_all[:, :-1]
        if c.policy_actions == "taken":
            p_err = (self.gather(qp, a) - self.gather(target_p, a)) ** 2
        else:
            p_err = ((qp - target_p) ** 2).mean(-1)
        policy_loss = self.masked_mean(p_err, mask)

        norm = self.step_all({"critic": critic_loss, "policy": policy_loss, "encoder": enc_loss})["critic"]
        self.track_usage(z_idx, team[:, :-1], mask)
        coop = self.info.coop_action
        return {
            "td_loss": td_loss.item(),
            "alone_loss": alone_loss.item(),
            "coll_loss": coll_loss.item(),
            "policy_loss": policy_loss.item(),
            "encoder_loss": enc_loss.item(),
            "z_used": float(self.allowed().sum()),
            "coop_phi": self.masked_mean(phi[..., coop] * team[:, :-1], mask).item(),
            "grad_norm": norm,
        }

    @torch.no_grad()
    def track_usage(self, z_idx, team, mask) -> None:
        """EMA of the categories emitted for agents with a team on real steps."""
        w = (team * mask.unsqueeze(-1)).flatten()
        counts = torch.zeros(self.z).index_add_(0, z_idx.flatten(), w.float())
        freq = counts / counts.sum().clamp_min(1.0)
        d = self.cfg.avgm.z_usage_decay
        self.z_usage = d * self.z_usage + (1 - d) * freq
        self.usage_steps += 1

    def extra_state(self):
        return {"z_usage": self.z_usage.clone(), "usage_steps": self.usage_steps}

    def load_extra_state(self, state):
        self.z_usage = state["z_usage"].clone()
        self.usage_steps = state["usage_steps"]
