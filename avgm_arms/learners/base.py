"""The learner skeleton every algorithm shares.

A learner owns its networks (online and target copies in one ``ModuleDict``), its optimisers and
the update counter. The skeleton provides what every algorithm needs and would otherwise copy:
agent inputs, epsilon-greedy acting through ``self.actor`` (one batched forward for all envs),
TD targets, masked means over padded steps, gradient clipping, hard target-network copies and
checkpoint state. An algorithm implements ``build()`` and ``losses(batch)`` and nothing else.

Shapes: B episodes, T steps, N agents, A actions, I agent-input size (observation [+ agent id]).
"""

from __future__ import annotations

import copy
from typing import Any, Protocol

import torch
from torch import nn

from avgm_arms.buffer import EpisodeBatch
from avgm_arms.config import ConfigError, ModelSection, TrainSection
from avgm_arms.envs.base import EnvInfo
from avgm_arms.modules import AgentNet


def resolve_device(name: str) -> torch.device:
    """``train.device`` as a torch device: cpu, cuda, or auto (cuda where torch sees a GPU)."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("train.device: 'cuda', but torch sees no GPU here (torch.cuda.is_available() is False); "
                          "valid: cpu, cuda, auto")
    return torch.device(name)


def keep_freed_memory() -> bool:
    """Let this process's C allocator (glibc) keep the memory of freed tensors for the next ones
    instead of handing it back to the system: an update's large temporaries (AVGM's z* search: tensors
    of 12-25 MB on the 3-agent grid preset, 60-125 MB with 8 agents) then reuse warm pages instead of
    faulting in fresh ones, which cost about a fifth of an AVGM update. Every tensor comes from the heap
    (no ``mmap`` of its own: glibc maps anything above its threshold afresh and unmaps it on free, so a
    size limit would leave the larger teams' tensors faulting), and the heap is trimmed only above 2 GiB
    free, so the process keeps its peak memory. Returns False where the C library has no ``mallopt``
    (not glibc); nothing changes there."""
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_max = -1, -4  # glibc's malloc.h
    return bool(mallopt(m_mmap_max, 0)) and bool(mallopt(m_trim_threshold, 2**31 - 1))


class LearnerConfig(Protocol):
    """What a learner reads of a run config (:class:`avgm_arms.run.RunConfig`): the shared sections,
    the seed and, as the attribute named by ``Learner.config_key``, its own options."""

    seed: int
    train: TrainSection
    model: ModelSection


class Learner:
    """Base class; subclasses set ``self.actor`` and optimisers in ``build`` and implement ``losses``."""

    #: the run config section holding this algorithm's options, declared with its ``Config`` in the
    #: learner's module (None: it has none)
    config_key: str | None = None
    #: keys of the dict ``update`` returns, in metrics.csv column order
    loss_names: tuple[str, ...] = ("td_loss", "grad_norm")

    def __init__(self, info: EnvInfo, cfg: LearnerConfig):
        self.info, self.cfg = info, cfg
        self.tcfg, self.mcfg = cfg.train, cfg.model
        self.n, self.n_actions = info.n_agents, info.n_actions
        self.in_dim = info.obs_dim + (info.n_agents if self.mcfg.agent_id else 0)
        self.nets = nn.ModuleDict()
        self.optimisers: dict[str, torch.optim.Optimizer] = {}
        self.params: dict[str, list[nn.Parameter]] = {}
        self.updates = 0
        self.generator = torch.Generator().manual_seed(cfg.seed + 7919)  # learner-side sampling, on the CPU
        self.device = resolve_device(self.tcfg.device)
        self.actor: AgentNet
        self.build()
        self.nets.to(self.device)  # in place: the optimisers keep their parameters

    # -- to implement -----------------------------------------------------------------------------
    def build(self) -> None:
        raise NotImplementedError

    def losses(self, batch: EpisodeBatch) -> dict[str, float]:
        """Compute the losses on ``batch``, take the optimiser steps, return scalars for logging."""
        raise NotImplementedError

    # -- building helpers ---------------------------------------------------------------------------
    def agent_net(self, out_dim: int) -> AgentNet:
        return AgentNet(self.in_dim, out_dim, self.mcfg.hidden, self.mcfg.rnn)

    def add_targets(self, *names: str) -> None:
        """Create frozen target copies ``target_<name>`` of the named networks."""
        for name in names:
            target = copy.deepcopy(self.nets[name])
            target.requires_grad_(False)
            self.nets[f"target_{name}"] = target

    def add_optimiser(self, name: str, *nets: str) -> None:
        params = [p for n in nets for p in self.nets[n].parameters()]
        t = self.tcfg
        # foreach: one kernel per step for all parameters instead of one per tensor
        if t.optimizer == "rmsprop":
            opt = torch.optim.RMSprop(params, lr=t.lr, alpha=t.rmsprop_alpha, eps=t.optim_eps, foreach=True)
        else:
            opt = torch.optim.Adam(params, lr=t.lr, eps=t.optim_eps, foreach=True)
        self.optimisers[name], self.params[name] = opt, params

    # -- acting -------------------------------------------------------------------------------------
    def agent_inputs(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (..., N, O) -> inputs (..., N, I): the observation, plus a one-hot agent id if configured."""
        if not self.mcfg.agent_id:
            return obs
        eye = torch.eye(self.n, dtype=obs.dtype, device=obs.device).expand(*obs.shape[:-2], self.n, self.n)
        return torch.cat([obs, eye], -1)

    def init_hidden(self, batch: int, n_agents: int | None = None) -> torch.Tensor | None:
        """Recurrent state (E, N, H) for ``batch`` environments of ``n_agents`` (default: the trained
        count; acting takes any count, as the agents share one network), or None for feed-forward agents."""
        return torch.zeros(batch, n_agents or self.n, self.mcfg.hidden, device=self.device) if self.mcfg.rnn else None

    @torch.no_grad()
    def act(self, obs: torch.Tensor, hidden: torch.Tensor | None, epsilon: float,
            generator: torch.Generator):
        """obs (E, N, O) for E environments -> actions (E, N) long on the CPU, next hidden.

        One batched forward pass of ``self.actor`` for every agent of every environment;
        epsilon-greedy with ``generator`` (a CPU generator; greedy when epsilon == 0).
        """
        q, hidden = self.actor(self.agent_inputs(obs.to(self.device)).unsqueeze(1), hidden)
        return self.epsilon_greedy(q[:, 0], epsilon, generator), hidden

    def epsilon_greedy(self, q: torch.Tensor, epsilon: float, generator: torch.Generator) -> torch.Tensor:
        """q (E, N, A) -> argmax actions (E, N) long on the CPU, each replaced by a uniform one with
        probability ``epsilon`` (draws from ``generator`` only when epsilon > 0)."""
        actions = q.argmax(-1).cpu()
        if epsilon > 0:
            explore = torch.rand(actions.shape, generator=generator) < epsilon
            random = torch.randint(self.n_actions, actions.shape, generator=generator)
            actions = torch.where(explore, random, actions)
        return actions

    def draw_latents(self, states: torch.Tensor | None, greedy: bool, generator: torch.Generator) -> torch.Tensor | None:
        """An episode-level latent per environment, drawn at reset from the initial global states
        (E, S) (None where the caller has none) and held for the episode: (E,) long, passed to
        ``act(..., latent=)`` and stored in the buffer (``EpisodeBatch.latent``). None: this learner
        has no latent (every learner but MAVEN)."""
        return None

    def observe(self, episodes: dict) -> None:
        """The training episodes just collected (the runner's arrays, as they enter the replay
        buffer), for what a learner updates on-policy (MAVEN's latent policy); nothing by default."""

    @classmethod
    def ties_agent_count(cls, cfg: LearnerConfig) -> bool:
        """Whether the acting networks of ``cfg`` take the trained agent count (so transfer cannot
        change it): a one-hot agent id on the input."""
        return cfg.model.agent_id

    @torch.no_grad()
    def explain(self, obs: torch.Tensor, hidden: torch.Tensor | None, **sight) -> dict[str, torch.Tensor]:
        """What a recording shows of this learner's decision for obs (E, N, O): ``q`` (E, N, A).
        ``sight`` (the env's ``visible`` and ``relative``) is for learners that use them (AVGM)."""
        q, _ = self.actor(self.agent_inputs(obs.to(self.device)).unsqueeze(1), hidden)
        return {"q": q[:, 0]}

    # -- training helpers ---------------------------------------------------------------------------
    def update(self, batch: EpisodeBatch) -> dict[str, float]:
        stats = self.losses(batch.to(self.device))
        self.updates += 1
        if self.updates % self.tcfg.target_update_interval == 0:
            self.sync_targets()
        return stats

    def sync_targets(self) -> None:
        for name in list(self.nets):
            if name.startswith("target_"):
                self.nets[name].load_state_dict(self.nets[name.removeprefix("target_")].state_dict())

    @staticmethod
    def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Mean of x (B, T, ...) over real steps: mask (B, T) is 1 for real steps, 0 for padding."""
        m = mask.reshape(mask.shape + (1,) * (x.dim() - mask.dim())).expand_as(x)
        return (x * m).sum() / m.sum().clamp_min(1.0)

    def td_target(self, batch: EpisodeBatch, next_value: torch.Tensor) -> torch.Tensor:
        """y = r + gamma (1 - terminated) next_value; next_value (B, T) or per agent (B, T, N)."""
        r, done = batch.reward, batch.terminated
        if next_value.dim() == 3:
            r, done = r.unsqueeze(-1), done.unsqueeze(-1)
        return r + self.tcfg.gamma * (1.0 - done) * next_value

    def step(self, name: str, loss: torch.Tensor) -> float:
        """One optimiser step on ``loss`` with gradient-norm clipping; returns the pre-clip norm."""
        return self.step_all({name: loss})[name]

    def step_all(self, losses: dict[str, torch.Tensor]) -> dict[str, float]:
        """One step of each named optimiser on its loss, from a single backward pass.

        Backpropagating the sum gives every parameter the gradient of every loss that reaches it
        (normally only its own optimiser's; AVGM's ``critic_trains_encoder`` lets the TD loss reach the
        encoder on purpose); each group is clipped on its own.
        Returns the pre-clip gradient norm of each group.
        """
        for name in losses:
            self.optimisers[name].zero_grad(set_to_none=True)
        sum(losses.values()).backward()
        norms = {}
        for name in losses:
            norms[name] = float(nn.utils.clip_grad_norm_(self.params[name], self.tcfg.grad_norm_clip,
                                                         foreach=True))
            self.optimisers[name].step()
        return norms

    @staticmethod
    def gather(q: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """q (..., A), actions (...) long -> (...)."""
        return q.gather(-1, actions.unsqueeze(-1)).squeeze(-1)

    # -- checkpointing ------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "nets": self.nets.state_dict(),
            "optimisers": {k: o.state_dict() for k, o in self.optimisers.items()},
            "updates": self.updates,
            "generator": self.generator.get_state(),
            "extra": self.extra_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.nets.load_state_dict(state["nets"])
        for k, o in self.optimisers.items():
            o.load_state_dict(state["optimisers"][k])
        self.updates = state["updates"]
        self.generator.set_state(state["generator"])
        self.load_extra_state(state.get("extra", {}))

    def extra_state(self) -> dict[str, Any]:
        return {}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        pass


class ValueLearner(Learner):
    """Individual Q_i(tau_i, a_i) networks mixed into Q_tot by ``self.mixer_name``; the executed
    policy is argmax Q_i. IQL, VDN and QMIX are this class with a different mixer; QPLEX and WQMIX
    override ``mix`` and ``losses``.
    """

    mixer_name = "qmix"

    def build(self) -> None:
        self.nets["agent"] = self.agent_net(self.n_actions)
        self.nets["mixer"] = self.make_mixer()
        self.add_targets("agent", "mixer")
        self.actor = self.nets["agent"]
        self.add_optimiser("td", "agent", "mixer")

    def make_mixer(self) -> nn.Module:
        from avgm_arms.modules import make_mixer

        return make_mixer(self.mixer_name, self.n, self.info.state_dim, embed=self.mcfg.mixer_embed,
                          hypernet_embed=self.mcfg.hypernet_embed)

    def mix(self, mixer: nn.Module, chosen: torch.Tensor, max_qs: torch.Tensor, actions: torch.Tensor,
            states: torch.Tensor) -> torch.Tensor:
        """chosen, max_qs (B, T, N); actions (B, T, N) long; states (B, T, S) -> Q_tot."""
        return mixer(chosen, states)

    def q_values(self, batch: EpisodeBatch):
        """Online Q (B, T+1, N, A) and the targets y for the replayed steps."""
        x = self.agent_inputs(batch.obs)
        q, _ = self.nets["agent"](x)
        with torch.no_grad():
            tq, _ = self.nets["target_agent"](x)
            nxt = tq[:, 1:]
            greedy = (q[:, 1:] if self.tcfg.double_q else nxt).argmax(-1)
            next_q = self.gather(nxt, greedy)
            next_tot = self.mix(self.nets["target_mixer"], next_q, next_q, greedy, batch.state[:, 1:])
            y = self.td_target(batch, next_tot)
        return q, y

    def losses(self, batch: EpisodeBatch) -> dict[str, float]:
        q, y = self.q_values(batch)
        q_t = q[:, :-1]
        chosen = self.gather(q_t, batch.actions)
        q_tot = self.mix(self.nets["mixer"], chosen, q_t.max(-1).values, batch.actions, batch.state[:, :-1])
        loss = self.masked_mean((q_tot - y) ** 2, batch.mask)
        return {"td_loss": loss.item(), "grad_norm": self.step("td", loss)}
