"""A non-monotonic team matrix game, generalised to N agents: fast checks of credit assignment.

Action 0 is "cooperate" (the lift); actions 1.. are lazy. One play pays the team ``R`` if at least
``min_cooperators`` (k, default all N) agents cooperate, ``-P`` if 1..k-1 do, and ``0`` if nobody
does: with k = N = 2 the paper's appendix table (Table 4). Every agent receives the team reward. ``episode_limit`` > 1
repeats the game; the observation is ``[1, t / episode_limit]``, the state the same.

By the paper's Eq. (5), individual utilities ``Q_i(tau_i, a_i)`` cannot represent the optimum when
``R / P < (2 p_l - 1) / (1 - p_l)``, where ``p_l`` is the probability that the other agent is lazy.
Under uniform exploration with ``n_actions = 3`` and two agents ``p_l = 2/3``, so any ``P > R`` defeats
monotonic factorisation; :func:`eq5_boundary` gives the bound for any N, k and p_l.

Same ``infos`` contract as every task: every agent sees every other (``visible``), ``relative`` is zero,
``energy`` splits the penalty among the lone cooperators, ``success`` is "at least k cooperate", ``lone_lift`` marks agents that cooperated when the joint action was not all-cooperate.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from avgm_arms.config import StrictModel
from avgm_arms.envs.base import EnvInfo, TeamEnv

COOPERATE = 0
REL_DIM = 2


class Config(StrictModel):
    """The matrix game's parameters."""

    task: Literal["matrix"] = "matrix"
    n_agents: int = Field(2, ge=2, description="number of players")
    n_actions: int = Field(3, ge=2, description="action 0 cooperates, the others are lazy")
    min_cooperators: int | None = Field(
        None, ge=1, description="k: cooperators needed for R (default: every agent)")
    reward: float = Field(1.0, gt=0, le=1e6, description="R: team payoff when at least k agents cooperate")
    penalty: float = Field(2.0, ge=0, le=1e6, description="P: team cost when 1..k-1 agents cooperate")

    @model_validator(mode="after")
    def _k_at_most_n(self):
        if self.min_cooperators is not None and self.min_cooperators > self.n_agents:
            raise ValueError(f"min_cooperators ({self.min_cooperators}) must be at most n_agents ({self.n_agents})")
        return self

    @property
    def k(self) -> int:
        return self.n_agents if self.min_cooperators is None else self.min_cooperators
    episode_limit: int = Field(1, ge=1, description="plays per episode")
    seed: int | None = Field(None, ge=0, le=2**32 - 1, description="seed of the env's generator (the game is deterministic)")


def eq5_boundary(n_agents: int, k: int, p_lazy: float) -> float:
    """The R/P below which the paper's Eq. (5) predicts that ``Q_i(tau_i, a_i)`` prefers a lazy action.

    The appendix's argument (its Eq. 7) for this game: agent i's utility averages the team reward over
    the others' actions, each other agent lazy with probability ``p_lazy`` independently; i is lazy-greedy
    when E[r(lazy, u_-i) - r(cooperate, u_-i)] > 0. With c the other cooperators, c ~ Bin(N - 1, 1 - p_l),
    the difference is -(R + P) at c = k - 1, +P at c = 0 < k - 1 and 0 elsewhere, so the bound is
    Pr(c = 0) / Pr(c = k - 1) - 1 = p_l^(k-1) / (C(N-1, k-1) (1 - p_l)^(k-1)) - 1: with N = k = 2 the
    paper's (2 p_l - 1) / (1 - p_l). k = 1 never fails (returns -inf); under uniform exploration
    p_l = (A - 1) / A and the bound is (A - 1)^(k-1) / C(N-1, k-1) - 1 (N = k = 2: A - 2).
    """
    if not 1 <= k <= n_agents or not 0.0 <= p_lazy <= 1.0:
        raise ValueError(f"eq5_boundary: need 1 <= k <= n_agents and 0 <= p_lazy <= 1, got {n_agents=}, {k=}, {p_lazy=}")
    if k == 1:
        return -math.inf
    if p_lazy == 1.0:
        return math.inf
    return (p_lazy / (1.0 - p_lazy)) ** (k - 1) / math.comb(n_agents - 1, k - 1) - 1.0


class Env(TeamEnv):
    """PettingZoo ParallelEnv of the matrix game; agents ``agent_0 .. agent_{N-1}``."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        n = cfg.n_agents
        names = ("cooperate",) + tuple(f"lazy_{k}" for k in range(1, cfg.n_actions))
        self._init_spaces(
            EnvInfo(
                n_agents=n,
                n_actions=cfg.n_actions,
                obs_dim=2,
                state_dim=2,
                rel_dim=REL_DIM,
                episode_limit=cfg.episode_limit,
                action_names=names,
                coop_action=COOPERATE,
                lazy_action=COOPERATE + 1,
            )
        )
        self._visible = ~np.eye(n, dtype=bool)
        self._t = 0

    def payoff(self, actions: np.ndarray) -> float:
        """Team reward of one joint action (N,)."""
        count = int((actions == COOPERATE).sum())
        if count >= self.cfg.k:
            return self.cfg.reward
        if count > 0:
            return -self.cfg.penalty
        return 0.0

    def _obs(self) -> np.ndarray:
        row = np.array([1.0, self._t / self.cfg.episode_limit], dtype=np.float32)
        return np.tile(row, (self.cfg.n_agents, 1))

    def _state(self) -> np.ndarray:
        return np.array([1.0, self._t / self.cfg.episode_limit], dtype=np.float32)

    def _infos(self, actions: np.ndarray | None) -> dict:
        n = self.cfg.n_agents
        coop = np.zeros(n, bool) if actions is None else actions == COOPERATE
        success = bool(coop.sum() >= self.cfg.k)
        lone = coop & (not success)
        energy = np.where(lone, self.cfg.penalty / max(int(lone.sum()), 1), 0.0)
        return {
            "visible": self._visible.copy(),
            "relative": np.zeros((n, n, REL_DIM), dtype=np.float32),
            "energy": energy.astype(np.float64),
            "success": success,
            "lone_lift": lone,
        }

    def _reset(self, rng: np.random.Generator):
        self._t = 0
        return self._obs(), self._infos(None)

    def _step(self, actions: np.ndarray):
        r = self.payoff(actions)
        self._t += 1
        infos = self._infos(actions)
        terminated = self._t >= self.cfg.episode_limit
        rewards = np.full(self.cfg.n_agents, r, dtype=np.float32)
        return self._obs(), rewards, terminated, False, infos
