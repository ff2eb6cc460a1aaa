"""AVGM: adaptive value decomposition with greedy marginal contribution (the paper's Method section).

Networks (parameters shared across agents):
  critic   Q_coll(tau_i, z, a): a trunk (``critic``) and ``coll_head`` (z is an input of one shared
           network; every category at once for the z* search); Q_alone(tau_i, a) its own network
           (``alone``; ``alone_net=shared``: the trunk's own head)
  mixer    QMIX mixer over Q_c (Eq. 7: Q_coll at the encoder's z_i when M_i > 0, else Q_alone)
  policy   Q_p(tau_i, a), the only network used to act (decentralised execution)
  encoder  attention over the neighbours' (relative features, actions) -> z_i, trained with the
           reward model p_r only (Eq. 12). Two measured deviations by default (README table):
           sigmoid gates instead of softmax weights (so that z_i can count cooperators), and z_i
           the code tanh(logits) instead of a straight-through one-hot category
           (``encoder_pool=softmax encoder_output=categorical`` is the paper's encoder)

Losses per update (three RMSprop optimisers: critic + mixer, policy, encoder + reward model):
  L_e  (sum_i p_r(o_i, z_i, a_i) - r_t)^2                                        (Eq. 12)
  L_TD (Q_tot(s, u) - y)^2, y = r + gamma Q_tot^-(s', max_a Q_c^-(tau', z', a))  (Eq. 6)
       z' from the replayed next actions (the reference code; the paper's max over u_{t+1} is
       not defined once u is replaced by categories)
       (+ with ``alone_td=team``, an option: an independent TD loss on Q_alone where M_i > 0)
  L_p  (Q_p(tau, a) - phi*(tau, a))^2 where M_i > 0, (Q_p - Q_alone)^2 where M_i = 0  (Eq. 11),
       on every action (``policy_actions=taken``: on the taken one, the paper)
       phi*(a) = Q_coll(z*, a) - Q_coll(z*, a_l), (z*, a*) = argmax_{z, a} Q_coll    (Eq. 10)
       z* searched over the categories (codes) of candidate neighbour actions (:func:`candidate_actions`:
       all lazy, and "the m nearest take b, the rest lazy" for every b and m) and the replayed one
       (``replayed_tie``, an option: the replayed one wins near-ties)

Ablations (``avgm`` config section): ``credit`` greedy | actual (phi with the replayed z) | none
(Q_coll(z*, a) directly), ``z_dim``, ``neighbours`` visible | all | half_visible.
"""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field, model_validator

from avgm_arms.config import ConfigError, StrictModel
from avgm_arms.learners.base import Learner
from avgm_arms.modules import ActionEncoder, RewardModel, greedy_marginal, make_mixer, select_neighbours
from avgm_arms.modules.avgm import (Attended, CollHead, candidate_actions, greedy_over_candidates, marginal,
                                    neighbour_actions, neighbour_relative, straight_through, tanh_)


class AVGMConfig(StrictModel):
    """AVGM options (defaults from the paper, or the reference code where the paper is silent)."""

    credit: Literal["greedy", "actual", "none"] = Field(
        "greedy", description="policy target: greedy marginal contribution (paper), actual "
        "(replayed z), none (Q_coll(z*, a))")
    z_dim: int = Field(32, ge=1, description="Z, the number of action categories")
    neighbours: Literal["visible", "all", "half_visible"] = Field(
        "visible", description="whose actions the encoder sees")
    max_neighbours: int = Field(4, ge=1, description="K nearest neighbours the encoder attends to")
    encoder_embed: int = Field(32, ge=1, description="attention embedding size")
    target_z: Literal["replayed", "greedy"] = Field(
        "replayed", description="z' in the TD target from the replayed next actions (reference code) "
        "or from the others' greedy Q_p actions")
    policy_actions: Literal["taken", "all"] = Field(
        "all", description="Eq. 11 on the taken action (the paper) or on every action (default: measured, "
        "grid lift better on every seed, no change elsewhere; README deviations table)")
    z_search: Literal["candidates", "usage"] = Field(
        "candidates", description="categories z* may take: those the encoder emits for this "
        "observation for the candidate neighbour actions (all lazy; the m nearest take b, the rest "
        "lazy) and the replayed one, or every category emitted recently anywhere (usage)")
    z_star: Literal["value", "marginal"] = Field(
        "value", description="which candidate category is z*: the one holding the largest Q_coll(z, a) "
        "(Eq. 10), or the one where the agent's own action changes Q_coll most, max_a Q_coll(z, a) - "
        "Q_coll(z, a_l) (marginal)")
    sample_z: bool = Field(False, description="train the encoder on sampled categories z ~ f(u^-) "
                           "(Gumbel straight-through) instead of the argmax (straight-through, as the "
                           "reference code); the critic always gets the argmax")
    alone_td: Literal["off", "team", "all"] = Field(
        "off", description="off: Q_alone learns through the mixed TD only, where M_i = 0 (the paper and "
        "reference code); team: also an independent TD loss on the team reward where M_i > 0 (measured: "
        "it makes the lazy action cooperative once the team succeeds); all: on every row")
    coll_td: bool = Field(
        False, description="also an independent TD loss on Q_coll(z, a) (team reward) where M_i > 0 "
        "(false: the paper, where Q_coll learns only through the mixer)")
    encoder_target: Literal["sum", "sum_and_each"] = Field(
        "sum", description="what trains the encoder: Eq. 12, sum_i p_r(o_i, z_i, a_i) = r_t (the paper); "
        "sum_and_each: also a second head predicting r_t from each agent's (o_i, z_i, a_i) alone, so that z_i "
        "must carry what the others' actions do to the reward (the sum alone can be fitted with fewer "
        "categories by shifting shares between agents)")
    critic_trains_encoder: bool = Field(
        False, description="let the TD loss's gradient reach the encoder through the straight-through "
        "category (false: the encoder learns from Eq. 12 only, as in the paper and the reference code)")
    encoder_pool: Literal["softmax", "sigmoid"] = Field(
        "sigmoid", description="how the encoder weighs the neighbours: softmax attention (the paper; its "
        "weighted mean cannot count: once cooperators draw all the weight, one, two or three of them give "
        "the same pooled vector) or independent sigmoid gates, sum_j sigmoid(score_j) e_j, which can "
        "(default: measured, the k-of-N matrix games with k >= 3 need it; README deviations table)")
    mixer: Literal["qmix", "vdn"] = Field(
        "qmix", description="the critic's mixer over Q_c: QMIX (the paper) or VDN, the sum, which is Eq. 4's "
        "additive decomposition r_tot = sum_i r_team^i")
    encoder_output: Literal["categorical", "continuous"] = Field(
        "continuous", description="what the encoder hands the reward model and Q_coll: one of Z categories "
        "(the paper: a straight-through one-hot of the argmax) or the Z-dimensional code tanh(logits) itself "
        "(continuous: the z* search then runs over the codes of the candidate neighbour actions). Default "
        "measured: trained by Eq. 12 through the straight-through argmax, the categories never split "
        "'one other cooperates' from 'two do' (README deviations table)")
    lazy_action: Literal["alone", "declared"] = Field(
        "alone", description="a_l, the lazy action of Eq. 8: argmax Q_alone (Eq. 9, the paper's practice) or the "
        "task's declared action that cannot lead to cooperation (stay, idle: the paper's definition of a_l). "
        "Where agents always see each other Q_alone is never trained (M_i = 0 never holds) and its argmax is "
        "that of an untrained network, a cooperative action in some seeds (``lazy_is_coop``); measured: "
        "declared did not help those seeds (README deviations table)")
    alone_net: Literal["separate", "shared"] = Field(
        "separate", description="Q_alone as its own network (separate: the paper's theta_2 beside Q_coll's "
        "theta_1, and the authors' code) or as a second head on Q_coll's trunk (shared; runs written before "
        "this option existed used it)")
    replayed_tie: float = Field(
        0.0, ge=0, description="in the policy target's z* search, take the replayed category (what the others "
        "did) whenever its best Q_coll is within this of the best candidate's (0: the plain argmax of Eq. 10, "
        "the paper). Where several joint actions of the others are equally good for agent i, e.g. a third "
        "agent on grid lift that could join the pair already lifting or start a second lift with one of "
        "them, the argmax picks one by noise, and the optimistic one costs P (README deviations table)")
    z_usage_decay: float = Field(0.99, gt=0, lt=1, description="EMA decay of category usage")
    z_min_usage: float = Field(1e-3, ge=0, description="categories used less are left out of z*")


    @model_validator(mode="after")
    def _continuous_needs_candidates(self):
        if self.encoder_output == "continuous" and self.z_search == "usage":
            raise ValueError("encoder_output 'continuous' needs z_search 'candidates' (a code has no usage count)")
        if self.replayed_tie > 0 and (self.z_search != "candidates" or self.credit == "actual"):
            raise ValueError("replayed_tie needs z_search 'candidates' and credit 'greedy' or 'none' (it picks among the "
                             "candidates of the greedy search)")
        if self.encoder_output == "continuous" and self.sample_z:
            raise ValueError("sample_z samples a category: it needs encoder_output 'categorical'")
        return self


class AVGMLearner(Learner):
    config_key = "avgm"
    loss_names = ("td_loss", "alone_loss", "coll_loss", "policy_loss", "encoder_loss", "z_used", "coop_phi",
                  "policy_follows_phi", "lazy_is_coop", "grad_norm")

    def build(self) -> None:
        c = self.cfg.avgm
        self.z = c.z_dim
        self.nets["critic"] = self.agent_net(self.n_actions)  # the trunk of Q_coll; its head is Q_alone if shared
        critics = ["critic", "coll_head", "mixer"]
        if c.alone_net == "separate":
            self.nets["alone"] = self.agent_net(self.n_actions)
            critics.append("alone")
        self.nets["coll_head"] = CollHead(self.nets["critic"].feature_dim, self.z, self.n_actions, self.mcfg.hidden)
        self.nets["mixer"] = make_mixer(c.mixer, self.n, self.info.state_dim, embed=self.mcfg.mixer_embed,
                                        hypernet_embed=self.mcfg.hypernet_embed)
        self.nets["policy"] = self.agent_net(self.n_actions)
        self.nets["encoder"] = ActionEncoder(self.in_dim, self.info.rel_dim, self.n_actions, self.z,
                                             c.encoder_embed, self.mcfg.hidden, pool=c.encoder_pool)
        self.nets["reward_model"] = RewardModel(self.in_dim, self.z, self.n_actions, self.mcfg.hidden)
        self.add_targets(*critics)
        self.actor = self.nets["policy"]
        self.add_optimiser("critic", *critics)
        self.add_optimiser("policy", "policy")
        encoder_nets = ["encoder", "reward_model"]
        if c.encoder_target == "sum_and_each":
            self.nets["team_reward_model"] = RewardModel(self.in_dim, self.z, self.n_actions, self.mcfg.hidden)
            encoder_nets.append("team_reward_model")
        self.add_optimiser("encoder", *encoder_nets)
        self.coop = torch.tensor(self.info.cooperative_actions, device=self.device)
        if c.lazy_action == "declared" and self.info.lazy_action is None:
            raise ConfigError("avgm.lazy_action: 'declared', but this task declares no lazy action; "
                              "valid choices here: 'alone'")
        self.z_usage = torch.zeros(self.z, device=self.device)  # EMA of how often each category is emitted
        self.usage_steps = 0  # for the EMA's bias correction

    # -- pieces -----------------------------------------------------------------------------------
    def lazy(self, alone: torch.Tensor) -> torch.Tensor:
        """a_l (...) for Q_alone values (..., A): argmax Q_alone (Eq. 9), or the task's declared lazy action."""
        if self.cfg.avgm.lazy_action == "declared":
            return torch.full(alone.shape[:-1], self.info.lazy_action, dtype=torch.long, device=alone.device)
        return alone.argmax(-1)

    def critic_values(self, prefix: str, x: torch.Tensor):
        """x (B, T, N, I) -> Q_coll (B, T, N, Z, A), Q_alone (B, T, N, A); prefix "" or "target_"."""
        feat, _ = self.nets[prefix + "critic"].features(x)
        return self.nets[prefix + "coll_head"].all(feat), self.alone_values(prefix, x, feat)

    def alone_values(self, prefix: str, x: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        """Q_alone (B, T, N, A) for inputs x (B, T, N, I) whose Q_coll trunk features are feat (a GRU
        needs the whole sequence in x)."""
        if self.cfg.avgm.alone_net == "separate":
            return self.nets[prefix + "alone"](x)[0]
        return self.nets[prefix + "critic"].out(feat)

    def attend(self, x, idx, valid, relative) -> Attended:
        """The encoder's attention for agents' inputs x (B, T, N, I) over their chosen neighbours."""
        return self.nets["encoder"].attend(x, neighbour_relative(idx, relative), valid)

    def encode(self, x, idx, valid, relative, actions):
        """Categories of the neighbours' actions: logits (B, T, N, Z) for agents' inputs x (B, T, N, I)."""
        return self.nets["encoder"].logits(self.attend(x, idx, valid, relative), neighbour_actions(idx, actions))

    def categories(self, logits: torch.Tensor):
        """The encoder's categories for logits (..., Z): the straight-through one-hot (..., Z) the
        reward model trains on, and the index (...) the critic sees. With ``sample_z`` the one-hot
        is a Gumbel sample z ~ f(u^-), but the critic still sees the argmax. With a continuous
        encoder output both are the code tanh(logits) (..., Z), the critic's without gradient."""
        if self.cfg.avgm.encoder_output == "continuous":
            code = torch.tanh(logits)
            return code, code.detach()
        z_st, z_idx = straight_through(logits, self.generator if self.cfg.avgm.sample_z else None)
        if self.cfg.avgm.sample_z:
            z_idx = logits.detach().max(-1).indices
        return z_st, z_idx

    def code(self, logits: torch.Tensor) -> torch.Tensor:
        """What the critic sees for logits (..., Z), without gradient: the category index (...) or,
        for a continuous encoder output, the code (..., Z)."""
        if self.cfg.avgm.encoder_output == "continuous":
            return torch.tanh(logits.detach())
        return logits.detach().max(-1).indices

    @torch.no_grad()
    def candidate_categories(self, att: Attended, idx: torch.Tensor, lazy: torch.Tensor,
                             z_replayed: torch.Tensor | None = None) -> torch.Tensor:
        """(..., N, C) long: the categories the encoder emits for each agent's observation for the
        candidate neighbour actions of :func:`candidate_actions` (built from every agent's lazy
        action ``lazy`` (..., N)), then the replayed category z_replayed (..., N) if given.

        att: the encoder's attention for these agents; idx (..., N, K) their chosen neighbours.
        """
        return self.candidates_of(att, neighbour_actions(idx, lazy), z_replayed)

    @torch.no_grad()
    def candidates_of(self, att: Attended, neighbour_lazy: torch.Tensor,
                      z_replayed: torch.Tensor | None = None) -> torch.Tensor:
        """:meth:`candidate_categories` from the neighbours' lazy actions (..., K) of any rows (...)."""
        acts = candidate_actions(neighbour_lazy, self.n_actions)  # (..., C, K)
        logits = self.nets["encoder"].logits(att, acts)
        if self.cfg.avgm.encoder_output == "continuous":  # codes (..., C, Z)
            z = tanh_(logits)  # tanh(logits), the candidates' many codes computed in place
        else:  # categories (..., C)
            z = self.code(logits)
        if z_replayed is None:
            return z
        dim = -2 if self.cfg.avgm.encoder_output == "continuous" else -1  # the candidates' axis
        return torch.cat([z, z_replayed.unsqueeze(dim)], dim)

    def allowed(self) -> torch.Tensor:
        """(Z,) bool: the categories the encoder has recently emitted (all before the first update)."""
        if self.usage_steps == 0:
            return torch.ones(self.z, dtype=torch.bool, device=self.device)
        usage = self.z_usage / (1 - self.cfg.avgm.z_usage_decay ** self.usage_steps)
        ok = usage > self.cfg.avgm.z_min_usage
        return ok if ok.any() else torch.ones_like(ok)

    def search(self, feat: torch.Tensor, lazy: torch.Tensor, att: Attended, idx: torch.Tensor,
               z_replayed: torch.Tensor | None = None, rows: torch.Tensor | None = None):
        """Greedy marginal contribution phi* (..., N, A) and z* (..., N) with the configured search,
        from the critic trunk's features feat (..., N, F): Q_coll is evaluated only at the candidate
        categories (every category for ``z_search=usage``).

        rows (..., N) bool: search only there (phi* and z* are 0 elsewhere). The update passes the
        rows where phi* is used (a team, a real step): the search costs per row, and after a task is
        solved most of a batch of short episodes padded to its longest is padding."""
        nl = neighbour_actions(idx, lazy)  # (..., N, K): each neighbour's lazy action
        if rows is None:
            return self.search_rows(feat, lazy, att, nl, z_replayed)
        phi_r, z_r = self.search_rows(feat[rows], lazy[rows], att[rows], nl[rows],
                                      None if z_replayed is None else z_replayed[rows])
        phi = phi_r.new_zeros(*lazy.shape, phi_r.shape[-1])
        phi[rows] = phi_r
        z_star = z_r.new_zeros(*lazy.shape, *z_r.shape[1:])
        z_star[rows] = z_r
        return phi, z_star

    def search_rows(self, feat: torch.Tensor, lazy: torch.Tensor, att: Attended, neighbour_lazy: torch.Tensor,
                    z_replayed: torch.Tensor | None = None):
        """:meth:`search` on rows (...) of any shape: feat (..., F), lazy (...), neighbour_lazy (..., K)."""
        by, head = self.cfg.avgm.z_star, self.nets["coll_head"]
        if self.cfg.avgm.z_search == "usage":
            return greedy_marginal(head.all(feat), lazy, self.allowed(), by=by)
        cand = self.candidates_of(att, neighbour_lazy, z_replayed)
        tie = self.cfg.avgm.replayed_tie if z_replayed is not None else 0.0
        return greedy_over_candidates(head.at(feat, cand), cand, lazy, by, last_tie=tie)

    def neighbours_without_draw(self, visible: torch.Tensor, relative: torch.Tensor):
        """The encoder's neighbours (indices, validity; (..., N, K)) for the env's ``visible``
        (..., N, N) and ``relative`` (..., N, N, D) without drawing from a random generator, as
        for explanations and diagnostics: ``half_visible`` (a random half in training) is taken as
        ``visible``."""
        c = self.cfg.avgm
        mode = "all" if c.neighbours == "all" else "visible"
        idx, valid, _ = select_neighbours(visible, relative, c.max_neighbours, mode)
        return idx, valid

    @torch.no_grad()
    def explain(self, obs: torch.Tensor, hidden: torch.Tensor | None, visible: torch.Tensor | None = None,
                relative: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """AVGM's credit assignment for obs (E, N, O), for recordings: ``q_p`` (E, N, A) the executed
        policy, ``phi`` (E, N, A) the greedy marginal contribution phi*(a) and ``z`` (E, N) its z*.

        With the env's ``visible`` (E, N, N) and ``relative`` (E, N, N, D), z* is searched as in
        training, over the categories of the candidate neighbour actions (no replayed actions exist
        before acting); without them, over the categories emitted recently. Nothing here draws from a
        random generator (``half_visible`` is taken as ``visible``).
        """
        c = self.cfg.avgm
        obs = obs.to(self.device)
        x = self.agent_inputs(obs).unsqueeze(1)  # (E, 1, N, I)
        feat, _ = self.nets["critic"].features(x)
        lazy = self.lazy(self.alone_values("", x, feat))
        if visible is None or relative is None or c.z_search == "usage":
            phi, z_star = greedy_marginal(self.nets["coll_head"].all(feat), lazy, self.allowed(), by=c.z_star)
        else:
            vis, rel = visible.to(self.device).unsqueeze(1), relative.to(self.device).unsqueeze(1)
            idx, valid = self.neighbours_without_draw(vis, rel)
            phi, z_star = self.search(feat, lazy, self.attend(x, idx, valid, rel), idx)
        q_p, _ = self.nets["policy"](x, hidden)
        return {"q_p": q_p[:, 0], "phi": phi[:, 0], "z": z_star[:, 0]}

    # -- update -------------------------------------------------------------------------------------
    def losses(self, batch):
        c = self.cfg.avgm
        x = self.agent_inputs(batch.obs)  # (B, T+1, N, I)
        x_t = x[:, :-1].contiguous()  # the replayed steps' inputs, copied once for the networks that take them
        a, mask = batch.actions, batch.mask  # (B, T, N), (B, T)
        idx, valid, m = select_neighbours(batch.visible, batch.relative, c.max_neighbours, c.neighbours,
                                          self.generator)
        team = m > 0  # (B, T+1, N): M_i > 0 selects Q_coll (Eq. 7)
        encoder = self.nets["encoder"]
        # the action-independent attention, once: it serves the replayed, next and candidate actions
        att = self.attend(x, idx, valid, batch.relative)

        # encoder + predictive reward model (Eq. 12), masked over padding
        logits = encoder.logits(att[:, :-1], neighbour_actions(idx[:, :-1], a))  # (B, T, N, Z)
        z_st, z_idx = self.categories(logits)
        p_r = self.nets["reward_model"](x_t, z_st, a)  # (B, T, N)
        enc_loss = self.masked_mean((p_r.sum(-1) - batch.reward) ** 2, mask)
        if c.encoder_target == "sum_and_each":  # every agent predicts r_t from its own view and z_i
            each = self.nets["team_reward_model"](x_t, z_st, a)
            enc_loss = enc_loss + self.masked_mean((each - batch.reward.unsqueeze(-1)) ** 2, mask)

        # critic: Q_c -> QMIX -> TD (Eq. 6, 7); z enters without gradient
        feat, _ = self.nets["critic"].features(x_t)  # (B, T, N, F)
        alone_t = self.alone_values("", x_t, feat)  # (B, T, N, A)
        q_alone = self.gather(alone_t, a)
        # z enters without gradient (the reference code) unless the critic also trains the encoder
        q_coll = self.gather(self.nets["coll_head"](feat, z_st if c.critic_trains_encoder else z_idx), a)
        q_c = torch.where(team[:, :-1], q_coll, q_alone)
        q_tot = self.nets["mixer"](q_c, batch.state[:, :-1])
        qp_all, _ = self.nets["policy"](x)  # (B, T+1, N, A)
        with torch.no_grad():
            greedy_next = qp_all[:, 1:].argmax(-1)
            if c.target_z == "replayed":  # the replayed a_{t+1}; the greedy action after the last step
                a_next = torch.cat([a[:, 1:], greedy_next[:, -1:]], 1)
            else:
                a_next = greedy_next
            z_next = self.code(encoder.logits(att[:, 1:].detach(), neighbour_actions(idx[:, 1:], a_next)))
            t_feat, _ = self.nets["target_critic"].features(x)  # whole sequence: a GRU needs it
            t_alone_max = self.alone_values("target_", x, t_feat)[:, 1:].amax(-1)  # (B, T, N)
            t_feat = t_feat[:, 1:]
            t_coll_max = self.nets["target_coll_head"](t_feat, z_next).amax(-1)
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
            feat_d, head = feat.detach(), self.nets["coll_head"]
            alone_d = alone_t.detach()  # the policy's target where M_i = 0
            lazy = self.lazy(alone_d)  # a_l (Eq. 9)
            if c.credit == "actual":
                phi = marginal(head(feat_d, z_idx), lazy)
            else:
                phi, z_star = self.search(feat_d, lazy, att[:, :-1].detach(), idx[:, :-1], z_idx,
                                          rows=team_rows > 0)
                if c.credit == "none":
                    phi = head(feat_d, z_star)
            target_p = torch.where(team[:, :-1].unsqueeze(-1), phi, alone_d)  # (B, T, N, A)
        qp = qp_all[:, :-1]
        if c.policy_actions == "taken":
            p_err = (self.gather(qp, a) - self.gather(target_p, a)) ** 2
        else:
            p_err = ((qp - target_p) ** 2).mean(-1)
        policy_loss = self.masked_mean(p_err, mask)

        norm = self.step_all({"critic": critic_loss, "policy": policy_loss, "encoder": enc_loss})["critic"]
        if c.encoder_output == "categorical":
            self.track_usage(z_idx, team[:, :-1], mask)
        return {
            "td_loss": td_loss.item(),
            "alone_loss": alone_loss.item(),
            "coll_loss": coll_loss.item(),
            "policy_loss": policy_loss.item(),
            "encoder_loss": enc_loss.item(),
            "z_used": float(self.allowed().sum()),
            **self.diagnostics(phi, qp.detach(), lazy, team_rows),
            "grad_norm": norm,
        }

    @torch.no_grad()
    def diagnostics(self, phi, qp, lazy, rows) -> dict[str, float]:
        """What says why a run fails, over the rows (B, T, N) where M_i > 0: ``coop_phi`` the mean
        phi* of the cooperative actions (all of them: the grid has four attacks), ``policy_follows_phi``
        how often argmax Q_p = argmax phi*, ``lazy_is_coop`` how often a_l is a cooperative action."""
        coop_phi = phi.index_select(-1, self.coop).mean(-1)
        follows = (qp.argmax(-1) == phi.argmax(-1)).float()
        lazy_coop = torch.isin(lazy, self.coop).float()
        return {"coop_phi": self.masked_mean(coop_phi, rows).item(),
                "policy_follows_phi": self.masked_mean(follows, rows).item(),
                "lazy_is_coop": self.masked_mean(lazy_coop, rows).item()}

    @torch.no_grad()
    def track_usage(self, z_idx, team, mask) -> None:
        """EMA of the categories emitted for agents with a team on real steps."""
        w = (team * mask.unsqueeze(-1)).flatten()
        counts = torch.zeros(self.z, device=z_idx.device).index_add_(0, z_idx.flatten(), w.float())
        freq = counts / counts.sum().clamp_min(1.0)
        d = self.cfg.avgm.z_usage_decay
        self.z_usage = d * self.z_usage + (1 - d) * freq
        self.usage_steps += 1

    def extra_state(self):
        return {"z_usage": self.z_usage.clone(), "usage_steps": self.usage_steps}

    def load_extra_state(self, state):
        self.z_usage = state["z_usage"].to(self.device).clone()
        self.usage_steps = state["usage_steps"]
