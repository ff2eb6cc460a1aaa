"""The grid-world tasks of the paper on MAgent2: one engine wrapper, four configs (lift, triplelift,
pursuit, tiger).

Agents and targets (cargo or prey) are two MAgent groups on a square map whose outermost ring is
MAgent's border wall: a ``map_size`` of 6 leaves a 4 x 4 playable interior. Each agent has 9 actions,
MAgent's own: 5 moves (``up, left, stay, right, down``) and 4 attacks on the orthogonal neighbours
(``attack_up ... attack_down``). MAgent runs the dynamics (moves, collisions, view windows, damage,
death, health recovery, the minimap); the attacks of one step act on the positions at the start of
that step, before anyone moves.

Payoff (the paper's): a target attacked by at least ``k`` agents in the same step is lifted (captured)
and pays ``R`` (in tiger ``R`` times the target's health fraction before the attack); every agent that
attacked and whose attack did not take part in a lift (it hit a wall, an empty cell, a teammate, or
a target with fewer than ``k`` attackers) pays ``P``; moving and staying pay 0. The sum is the team
reward, received by every agent. MAgent's reward rules pay per conjoined *pair* of attack events, so
they cannot express "R once per target when k or more attack"; the environment therefore computes
the payoff itself from the engine's positions and the attack offsets the engine reports
(``get_view2attack``), and uses a MAgent reward rule (``attack(agent, target)`` pays the target 1) as
an event counter to check, every step, that the engine saw the same attacks.

Shapes: N agents, M targets, V = 2 * view_range + 1, L = map_size, A = 9 actions, K = max_neighbours.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field

import magent2.gridworld as gw
import pydantic
from avgm_arms.config import StrictModel
from avgm_arms.envs.base import EnvInfo, TeamEnv

#: MAgent's move actions for speed 1, in its order, as (dx, dy) grid offsets (y grows downwards).
MOVES = {"up": (0, -1), "left": (-1, 0), "stay": (0, 0), "right": (1, 0), "down": (0, 1)}
_DIRS = {v: k for k, v in MOVES.items()}
VIEW_CHANNELS = 5  # wall, own group presence, own group hp, target presence, target hp
NEIGHBOUR_FEATURES = 3  # present, dx / view_range, dy / view_range

# -- config fields shared by the four tasks (each task module lists them with its own defaults) ----
MapSize = Annotated[int, Field(ge=4, le=64, description="side of the square map, MAgent's border walls "
                                                        "included (interior = map_size - 2)")]
Reward = Annotated[float, Field(ge=0, le=1e6, description="R: paid for each target lifted/captured by enough agents")]
Penalty = Annotated[float, Field(ge=0, le=1e6, description="P: paid by each attacking agent that achieved no cooperation")]
ViewRange = Annotated[int, Field(ge=1, le=10, description="radius of the circular view (cells); "
                                                          "an agent sees cells with dx^2 + dy^2 <= r^2")]
MaxSteps = Annotated[int, Field(gt=0, description="steps before truncation")]
MaxNeighbours = Annotated[int, Field(ge=1, description="nearest visible agents in the feature vector")]
Seed = Annotated[int | None, Field(ge=0, le=2**32 - 1, description="seed used by the first reset() without a seed")]


def check_fits(cfg, n_agents: int, n_targets: int, k: int) -> None:
    """Cross-field checks every grid config runs (raised as ValueError naming the fields)."""
    cells = (cfg.map_size - 2) ** 2
    if n_agents + n_targets > cells:
        raise ValueError(f"agents + targets ({n_agents} + {n_targets}) exceed the {cells} interior cells "
                         f"of map_size {cfg.map_size} (the border ring is wall)")
    if k > n_agents:
        raise ValueError(f"the agents needed together ({k}) must not exceed the number of agents ({n_agents})")


class GridEnv(TeamEnv):
    """MAgent2 grid task behind the TeamEnv surface. Task modules subclass it and set the flags.

    Observation of agent i (float32): its V x V x 5 MAgent view flattened, then the feature vector
    [x, y (interior coordinates scaled to [0, 1]), hp fraction, last action one-hot (A),
    K nearest visible agents x (present, dx / r, dy / r)].
    State: MAgent's global minimap at full resolution (L, L, 2 groups) flattened; tiger appends the
    targets' health map (L, L).
    ``coop_action`` is the first attack action; the attacks are ``coop_action .. A - 1``.

    Read-only attributes after reset/step (recording, scripted policies): ``pos`` (N, 2) agent cells
    (x, y); ``target_pos`` (M, 2) (-1 for dead targets), ``target_alive`` (M,), ``target_health``
    (M,) as a fraction of full health; ``offsets`` (A, 2) the cell each action moves to / attacks;
    ``attack_base``, ``k``, ``size``.
    """

    metadata = {"name": "grid_v0", "render_modes": [], "is_parallelizable": True}
    #: set by the task modules
    targets_move: bool = False  # targets take a uniformly random move each step (pursuit, tiger)
    lethal: bool = False  # attacks deal 1 damage; targets die at 0 health (tiger)
    health_scaled: bool = False  # a capture pays R * health fraction before the attack (tiger)
    lift_task: bool = False  # infos carry payload_lift

    def __init__(self, cfg, n_agents: int, n_targets: int, k: int, target_hp: float = 1.0,
                 target_recover: float = 0.0):
        self.cfg = cfg
        self.n, self.m, self.k = n_agents, n_targets, k
        self.size = cfg.map_size
        self.target_hp = float(target_hp)
        g = gw.Config()
        g.set({"map_width": self.size, "map_height": self.size, "embedding_size": 10, "minimap_mode": False})
        agent = g.register_agent_type("agent", {
            "width": 1, "length": 1, "hp": 1.0, "speed": 1, "view_range": gw.CircleRange(cfg.view_range),
            "attack_range": gw.CircleRange(1), "damage": 1.0 if self.lethal else 0.0, "step_recover": 0.0,
        })
        target = g.register_agent_type("target", {
            "width": 1, "length": 1, "hp": self.target_hp, "speed": 1 if self.targets_move else 0,
            "view_range": gw.CircleRange(1), "attack_range": gw.CircleRange(0), "damage": 0.0,
            "step_recover": float(target_recover),
        })
        ga, gt = g.add_group(agent), g.add_group(target)
        # event counter: each target receives 1 per agent that attacked it this step
        attacker, attacked = gw.AgentSymbol(ga, "any"), gw.AgentSymbol(gt, "any")
        g.add_reward_rule(gw.Event(attacker, "attack", attacked), receiver=[attacked], value=[1.0])
        self.world = gw.GridWorld(g)
        self.h_agent, self.h_target = self.world.get_handles()
        n_act = int(self.world.get_action_space(self.h_agent)[0])
        base, table = self.world.get_view2attack(self.h_agent)
        c = cfg.view_range
        order = np.argsort(table[table >= 0])
        attack_off = np.argwhere(table >= 0)[order][:, ::-1] - c  # (4, 2) as (dx, dy)
        self.attack_base = int(base)
        self.offsets = np.concatenate([np.array(list(MOVES.values())), attack_off]).astype(np.int64)  # (A, 2)
        assert len(self.offsets) == n_act == self.attack_base + len(attack_off), "unexpected MAgent action set"
        names = tuple(MOVES) + tuple(f"attack_{_DIRS[tuple(o)]}" for o in attack_off)
        self.n_target_actions = int(self.world.get_action_space(self.h_target)[0])
        v = 2 * cfg.view_range + 1
        assert tuple(self.world.get_view_space(self.h_agent)) == (v, v, VIEW_CHANNELS)
        obs_dim = v * v * VIEW_CHANNELS + 3 + n_act + cfg.max_neighbours * NEIGHBOUR_FEATURES
        state_dim = self.size * self.size * (2 + int(self.lethal))
        self._init_spaces(EnvInfo(
            n_agents=n_agents, n_actions=n_act, obs_dim=obs_dim, state_dim=state_dim, rel_dim=2,
            episode_limit=cfg.max_steps, action_names=names, coop_action=self.attack_base,
            coop_actions=tuple(range(self.attack_base, n_act)), lazy_action=list(MOVES).index("stay"),
        ))
        self._eye = np.eye(n_act, dtype=np.float32)

    # -- episode ------------------------------------------------------------------------------------
    def _reset(self, rng):
        w = self.world
        w.set_seed(int(rng.integers(0, 2**31 - 1)))  # MAgent's own generator follows the reset seed
        w.reset()
        inner = self.size - 2
        cells = rng.choice(inner * inner, size=self.n + self.m, replace=False)
        xy = np.stack([cells % inner, cells // inner], axis=1) + 1
        w.add_agents(self.h_agent, method="custom", pos=xy[: self.n].tolist())
        w.add_agents(self.h_target, method="custom", pos=xy[self.n :].tolist())
        self._target_id0 = int(w.get_agent_id(self.h_target)[0])
        self._t = 0
        self._last_action = np.full(self.n, list(MOVES).index("stay"), dtype=np.int64)
        self._read_world()
        zeros = np.zeros(self.n, bool)
        return self._observe(), self._infos(zeros, 0)

    def place(self, agents, targets, seed: int | None = 0):
        """Reset, then put the agents and targets at the given interior cells [(x, y), ...] (scripted
        scenarios and tests). Returns (observations, infos) like ``reset``."""
        agents, targets = np.asarray(agents, np.int64), np.asarray(targets, np.int64)
        if agents.shape != (self.n, 2) or targets.shape != (self.m, 2):
            raise ValueError(f"place: expected {self.n} agent and {self.m} target cells, got "
                             f"{len(agents)} and {len(targets)}")
        self.reset(seed=seed)
        w = self.world
        w.reset()
        w.add_agents(self.h_agent, method="custom", pos=agents.tolist())
        w.add_agents(self.h_target, method="custom", pos=targets.tolist())
        if w.get_num(self.h_agent) != self.n or w.get_num(self.h_target) != self.m:
            raise ValueError("place: cells must be distinct and inside the border walls")
        self._target_id0 = int(w.get_agent_id(self.h_target)[0])
        self._read_world()
        obs, infos = self._observe(), self._infos(np.zeros(self.n, bool), 0)
        return self._dicts(obs), self._per_agent(infos)

    def _read_world(self) -> None:
        """Cache positions, alive flags and health from the engine (after clear_dead)."""
        w = self.world
        self.pos = w.get_pos(self.h_agent).astype(np.int64)  # (N, 2) as (x, y)
        ids = w.get_agent_id(self.h_target) - self._target_id0
        self.target_alive = np.zeros(self.m, bool)
        self.target_alive[ids] = True
        self.target_pos = np.full((self.m, 2), -1, np.int64)
        self.target_health = np.zeros(self.m)
        if ids.size:
            self.target_pos[ids] = w.get_pos(self.h_target)
            tview, _ = w.get_observation(self.h_target)
            self.target_health[ids] = tview[:, tview.shape[1] // 2, tview.shape[2] // 2, 2]
        self._views = w.get_observation(self.h_agent)[0].reshape(self.n, -1).copy()

    def payoff(self, actions: np.ndarray):
        """Team reward of ``actions`` (N,) in the current positions.

        Returns (reward, captured (M,) bool, attacked target per agent (N,) or -1, lone (N,) bool).
        """
        attack = actions >= self.attack_base
        cell = np.full((self.size, self.size), -1, np.int64)
        live = np.flatnonzero(self.target_alive)
        cell[self.target_pos[live, 0], self.target_pos[live, 1]] = live
        aim = self.pos + self.offsets[actions]  # (N, 2), inside the map: the border is wall
        target = np.where(attack, cell[aim[:, 0], aim[:, 1]], -1)
        counts = np.bincount(target[target >= 0], minlength=self.m)
        captured = counts >= self.k
        lone = attack & ~((target >= 0) & captured[np.maximum(target, 0)])
        value = self.target_health if self.health_scaled else np.ones(self.m)
        reward = self.cfg.reward * float(value[captured].sum()) - self.cfg.penalty * float(lone.sum())
        return reward, captured, target, lone

    def _step(self, actions):
        w = self.world
        reward, captured, target, lone = self.payoff(actions)
        w.set_action(self.h_agent, actions.astype(np.int32))
        n_live = int(self.target_alive.sum())
        if n_live:
            moves = (self._rng.integers(0, self.n_target_actions, size=n_live) if self.targets_move
                     else np.zeros(n_live, np.int64))
            w.set_action(self.h_target, moves.astype(np.int32))
        w.step()
        if n_live:
            self._check_events(target, w.get_reward(self.h_target), w.get_alive(self.h_target))
        w.clear_dead()
        self._t += 1
        self._last_action = actions.copy()
        self._read_world()
        terminated = not self.target_alive.any()
        truncated = (not terminated) and self._t >= self.cfg.max_steps
        rewards = np.full(self.n, reward)
        return self._observe(), rewards, terminated, truncated, self._infos(lone, int(captured.sum()))

    def _check_events(self, target: np.ndarray, events: np.ndarray, alive: np.ndarray) -> None:
        """MAgent's attack events (per live target) must match the env's geometry; a target killed
        during the step may miss the events of attacks the engine resolved after its death."""
        counts = np.bincount(target[target >= 0], minlength=self.m)[self.target_alive]
        if np.any(events > counts) or np.any(events[alive] != counts[alive]):
            raise RuntimeError(f"MAgent's attack events {events.tolist()} disagree with the attacks the "
                               f"env computed {counts.tolist()}")

    # -- observations -------------------------------------------------------------------------------
    def _visibility(self):
        rel = self.pos[None, :, :] - self.pos[:, None, :]  # (N, N, 2): [i, j] = pos_j - pos_i
        visible = (rel**2).sum(-1) <= self.cfg.view_range**2
        np.fill_diagonal(visible, False)
        return visible, rel.astype(np.float32)

    def _observe(self) -> np.ndarray:
        cfg, n = self.cfg, self.n
        visible, rel = self._visibility()
        coords = (self.pos - 1) / max(self.size - 3, 1)
        hp = np.ones((n, 1))  # agents take no damage (targets cannot attack)
        kk = cfg.max_neighbours
        dist = np.where(visible, (rel**2).sum(-1), np.inf)
        order = np.argsort(dist, axis=1, kind="stable")[:, :kk]
        present = np.take_along_axis(visible, order, axis=1)
        near = np.concatenate([present[..., None], np.take_along_axis(rel, order[..., None], axis=1)
                               / cfg.view_range], axis=-1) * present[..., None]
        if near.shape[1] < kk:
            near = np.concatenate([near, np.zeros((n, kk - near.shape[1], NEIGHBOUR_FEATURES))], axis=1)
        feats = np.concatenate([coords, hp, self._eye[self._last_action], near.reshape(n, -1)], axis=1)
        return np.concatenate([self._views, feats], axis=1).astype(np.float32)

    def _state(self) -> np.ndarray:
        mm = self.world.get_global_minimap(self.size, self.size).ravel()
        if not self.lethal:
            return mm.astype(np.float32)
        health = np.zeros((self.size, self.size), np.float32)
        live = np.flatnonzero(self.target_alive)
        health[self.target_pos[live, 1], self.target_pos[live, 0]] = self.target_health[live]
        return np.concatenate([mm, health.ravel()]).astype(np.float32)

    def _infos(self, lone: np.ndarray, n_success: int) -> dict:
        visible, rel = self._visibility()
        info = {
            "visible": visible, "relative": rel, "energy": np.where(lone, self.cfg.penalty, 0.0),
            "success": n_success > 0, "lone_lift": lone.copy(), "n_success": n_success,
            "targets_alive": int(self.target_alive.sum()),
            "cell": self.pos.copy(),  # (N, 2) each agent's own (x, y)
            # the targets' cells (x, y), (-1, -1) once dead; a tuple, shared by every agent's infos
            "target_cells": tuple(map(tuple, self.target_pos.tolist())),
        }
        if self.lift_task:
            info["payload_lift"] = float(n_success > 0)
        return info


# -- what the four task modules share: configs and envs differ only in defaults and flags ---------
class GridConfig(StrictModel):
    """Fields of every grid task; task modules override the defaults (the paper's Table 2)."""

    map_size: MapSize = 6
    reward: Reward = 1.0
    penalty: Penalty = 0.3
    view_range: ViewRange = 5
    max_neighbours: MaxNeighbours = 3
    max_steps: MaxSteps = 100
    seed: Seed = None


class CargoConfig(GridConfig):
    """Lift tasks: immobile, unbreakable cargo lifted by ``min_lifters`` agents attacking together."""

    n_agents: int = Field(3, ge=1, le=64, description="number of agents")
    n_cargo: int = Field(3, ge=1, le=64, description="number of cargo (immobile, unbreakable)")
    min_lifters: int = Field(2, ge=1, description="k: agents that must attack a cargo together to lift it")

    @pydantic.model_validator(mode="after")
    def _fits(self):
        check_fits(self, self.n_agents, self.n_cargo, self.min_lifters)
        return self


class PreyConfig(GridConfig):
    """Predator-prey tasks: randomly moving prey captured by ``min_attackers`` agents together."""

    n_agents: int = Field(4, ge=1, le=64, description="number of agents (predators)")
    n_prey: int = Field(4, ge=1, le=64, description="number of prey (random movers)")
    min_attackers: int = Field(2, ge=1, description="k: agents that must attack a prey together to capture it")
    map_size: MapSize = 7
    reward: Reward = 1.5

    @pydantic.model_validator(mode="after")
    def _fits(self):
        check_fits(self, self.n_agents, self.n_prey, self.min_attackers)
        return self


class CargoEnv(GridEnv):
    """A lift task built from a :class:`CargoConfig`."""

    lift_task = True

    def __init__(self, cfg: CargoConfig):
        super().__init__(cfg, cfg.n_agents, cfg.n_cargo, cfg.min_lifters)


class PreyEnv(GridEnv):
    """A predator-prey task built from a :class:`PreyConfig`."""

    targets_move = True

    def __init__(self, cfg: PreyConfig, **kwargs):
        super().__init__(cfg, cfg.n_agents, cfg.n_prey, cfg.min_attackers, **kwargs)
