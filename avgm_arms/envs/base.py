"""What every avgm-arms task shares: the env-facts record and the PettingZoo surface.

A task subclasses :class:`TeamEnv` and implements ``_reset(rng)`` and ``_step(actions)``; this
class validates actions, fills the PettingZoo dicts and checks that nothing non-finite escapes.

``infos[agent]`` contract (every task):
    visible   bool (N,)      which other agents this agent observes now (itself False)
    relative  float32 (N, D) the other agents' positions relative to this agent
    energy    float >= 0     this agent's energy / penalty cost this step
    success   bool           the team achieved the cooperative goal this step
    lone_lift bool           this agent took the cooperative action and cooperation failed
    (lift tasks) payload_lift float  metres (or cargo count) lifted
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv


@dataclass(frozen=True)
class EnvInfo:
    """Static facts a learner needs; never written back into the config."""

    n_agents: int
    n_actions: int
    obs_dim: int
    state_dim: int
    rel_dim: int  # D of infos["relative"]
    episode_limit: int  # macro-steps before truncation
    action_names: tuple[str, ...]
    coop_action: int  # index of the cooperative action (lone use of it is penalised)
    coop_actions: tuple[int, ...] = ()  # every cooperative action where there are several (grid attacks)
    lazy_action: int | None = None  # an action that cannot lead to cooperation (stay, idle), where the task has one

    @property
    def cooperative_actions(self) -> tuple[int, ...]:
        return self.coop_actions or (self.coop_action,)


class PhysicsError(RuntimeError):
    """The simulation became unstable (NaN or MuJoCo instability warning)."""


class TeamEnv(ParallelEnv):
    """PettingZoo surface shared by the tasks. Subclasses set ``self.info`` and spaces."""

    metadata = {"render_modes": [], "is_parallelizable": True}
    info: EnvInfo

    def _init_spaces(self, info: EnvInfo, obs_low: float = -np.inf, obs_high: float = np.inf):
        self.info = info
        self.possible_agents = [self.agent_name(i) for i in range(info.n_agents)]
        self.agents = []
        self.action_names = info.action_names
        self._obs_space = gymnasium.spaces.Box(obs_low, obs_high, (info.obs_dim,), np.float32)
        self._act_space = gymnasium.spaces.Discrete(info.n_actions)
        self.state_space = gymnasium.spaces.Box(-np.inf, np.inf, (info.state_dim,), np.float32)
        # both PettingZoo forms: the methods below and these dicts (SuperSuit, TorchRL and EPyMARL's
        # PettingZoo wrapper read the dicts); every agent has the same spaces
        self.observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.action_spaces = {a: self._act_space for a in self.possible_agents}

    def agent_name(self, i: int) -> str:
        return f"agent_{i}"

    def observation_space(self, agent):
        self._check_agent(agent)
        return self._obs_space

    def action_space(self, agent):
        self._check_agent(agent)
        return self._act_space

    def _check_agent(self, agent) -> None:
        if agent not in self.possible_agents:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")

    # -- PettingZoo API -------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.reset_arrays(seed, options)
        return self._dicts(obs), self._per_agent(infos)

    def step(self, actions: dict):
        self._check_running()
        return self._step_dicts(self.step_arrays(self.action_array(actions)))

    def _step_dicts(self, result: tuple):
        """step_arrays' result as PettingZoo's five dicts."""
        obs, rewards, terminated, truncated, infos = result
        names = self.possible_agents
        return (
            self._dicts(obs),
            {a: float(rewards[i]) for i, a in enumerate(names)},
            {a: bool(terminated) for a in names},
            {a: bool(truncated) for a in names},
            self._per_agent(infos),
        )

    # -- the same episode as arrays (the Gymnasium face, envs/gym_face.py, reads these) ------------
    def reset_arrays(self, seed: int | None = None, options: dict | None = None):
        """Start an episode: observations (N, obs_dim) and the task's infos before the per-agent split.

        ``seed`` None: the first reset uses ``cfg.seed``, later ones continue the env's generator.
        """
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"reset(seed=...): expected None or an integer >= 0, got {seed!r}")
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"reset(options=...): expected None or a dict, got {type(options).__name__}")
        if seed is None and not hasattr(self, "_rng"):
            seed = getattr(self.cfg, "seed", None)
        if seed is not None or not hasattr(self, "_rng"):
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        return self._reset(self._rng)

    def step_arrays(self, actions: np.ndarray):
        """One step from validated int actions (N,): obs (N, obs_dim), rewards (N,), terminated,
        truncated, infos (the task's dict: arrays with a leading N axis and team scalars)."""
        self._check_running()
        return self._checked(self._step(actions))

    def _checked(self, result: tuple):
        """A task's step result, checked finite, with the episode closed where it ended."""
        obs, rewards, terminated, truncated, infos = result
        if not np.all(np.isfinite(obs)):
            raise PhysicsError("non-finite observation; the simulation is unstable")
        if terminated or truncated:
            self.agents = []
        return obs, rewards, bool(terminated), bool(truncated), infos

    @classmethod
    def _step_many(cls, envs: list, actions: list[np.ndarray], threads: int) -> list[tuple]:
        """``_step`` of several envs of this task; a task whose physics runs several envs in one
        call (co-lift) overrides it."""
        return [env._step(a) for env, a in zip(envs, actions)]

    def state(self) -> np.ndarray:
        """The global state (``state_space``) for a centralised critic; defined from the first reset()."""
        if not hasattr(self, "_rng"):
            raise RuntimeError("state() called before reset(); call reset() first")
        return self._state()

    def __reduce__(self):
        """Pickle the config and the random generator, not the simulator (MuJoCo's rollout and
        MAgent2's C handles do not pickle): the copy is a new env between episodes, so ``reset()``
        without a seed draws what the original's next ``reset()`` would (process pools, Ray)."""
        return _unpickle, (type(self), self.cfg, getattr(self, "_rng", None))

    def _check_running(self) -> None:
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")

    def action_array(self, actions: dict) -> np.ndarray:
        """Actions dict -> int array (N,); a missing agent or an out-of-range action is a ValueError."""
        n = self.info.n_actions
        if not isinstance(actions, dict):
            raise ValueError(f"step() takes a dict {{agent: action}} for {self.possible_agents}, got "
                             f"{type(actions).__name__}")
        out = np.empty(len(self.possible_agents), dtype=np.int64)
        for i, agent in enumerate(self.possible_agents):
            if agent not in actions:
                raise ValueError(f"missing action for agent '{agent}'; expected an int in [0, {n - 1}]")
            a = actions[agent]
            if isinstance(a, np.ndarray) and a.shape == ():
                a = a.item()
            if isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.integer)) or not 0 <= a < n:
                names = ", ".join(f"{k}={v}" for k, v in enumerate(self.action_names))
                raise ValueError(
                    f"invalid action {a!r} for agent '{agent}'; valid range [0, {n - 1}] ({names})"
                )
            out[i] = a
        extra = set(actions) - set(self.possible_agents)
        if extra:
            raise ValueError(f"actions for unknown agents {sorted(extra)}; agents are {self.possible_agents}")
        return out

    def _dicts(self, obs: np.ndarray) -> dict:
        return {a: obs[i].astype(np.float32, copy=True) for i, a in enumerate(self.possible_agents)}

    def _per_agent(self, infos: dict) -> dict:
        """Split arrays with a leading agent axis into per-agent entries; Python scalars are shared."""
        n = len(self.possible_agents)
        out = {}
        for i, agent in enumerate(self.possible_agents):
            out[agent] = {
                k: (v[i].copy() if isinstance(v, np.ndarray) and v.shape[:1] == (n,) else v)
                for k, v in infos.items()
            }
        return out

    # -- to implement -----------------------------------------------------------------------------
    def _reset(self, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
        """Return observations (N, obs_dim) and infos (arrays with a leading N axis)."""
        raise NotImplementedError

    def _step(self, actions: np.ndarray):
        """Return obs (N, obs_dim), rewards (N,), terminated, truncated, infos."""
        raise NotImplementedError

    def _state(self) -> np.ndarray:
        """The task's global state (state_dim,)."""
        raise NotImplementedError


def physics_threads(requested: int, n_envs: int) -> int:
    """Threads for stepping ``n_envs`` simulations: ``requested``, or every core this process may
    use where it is 0; never more than the envs. 0 back means the calling thread alone."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    n = min(requested or cores, n_envs)
    return 0 if n <= 1 else n


def step_many(envs: list[TeamEnv], actions: list[dict], threads: int = 1) -> list[tuple]:
    """``env.step(a)`` for every (env, a) pair of envs of one task, as PettingZoo's five dicts
    each; co-lift runs every env's substeps in one MuJoCo call on ``threads`` threads (0: the
    calling thread), with the same results as stepping them one by one."""
    arrays = []
    for env, a in zip(envs, actions):
        env._check_running()
        arrays.append(env.action_array(a))
    results = type(envs[0])._step_many(envs, arrays, threads)
    return [env._step_dicts(env._checked(r)) for env, r in zip(envs, results)]


def _unpickle(cls, cfg, rng):
    env = cls(cfg)
    if rng is not None:
        env._rng = rng
    return env
