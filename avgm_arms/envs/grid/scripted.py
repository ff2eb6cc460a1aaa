"""A scripted cooperative policy for the lift tasks: a reference for what a solved episode returns.

Every agent walks to its own free side of one chosen cargo (the one with enough free sides that is
nearest to the team) and, once ``k`` agents stand on their sides, they all attack it together every
step; nobody attacks before that, so the policy never pays the penalty.
"""

from __future__ import annotations

import itertools

import numpy as np

from avgm_arms.envs.grid.core import MOVES

_MOVE = {offset: i for i, offset in enumerate(MOVES.values())}
_STAY = _MOVE[(0, 0)]


def _first_step(size: int, start, goal, blocked: set) -> tuple[int, int] | None:
    """First move of a shortest interior path from start to goal avoiding ``blocked`` (BFS)."""
    if start == goal:
        return None
    first = {start: None}
    frontier = [start]
    while frontier:
        nxt = []
        for cell in frontier:
            for d in ((0, -1), (-1, 0), (1, 0), (0, 1)):
                c = (cell[0] + d[0], cell[1] + d[1])
                if c in first or c in blocked or not (1 <= c[0] <= size - 2 and 1 <= c[1] <= size - 2):
                    continue
                first[c] = d if cell == start else first[cell]
                if c == goal:
                    return first[c]
                nxt.append(c)
        frontier = nxt
    return None


def _distance(size: int, start, goal, blocked: set) -> float:
    """Steps of a shortest interior path avoiding ``blocked`` (inf if none)."""
    seen, frontier, d = {start}, [start], 0
    while frontier:
        if goal in frontier:
            return float(d)
        nxt = []
        for cell in frontier:
            for dx, dy in ((0, -1), (-1, 0), (1, 0), (0, 1)):
                c = (cell[0] + dx, cell[1] + dy)
                if c not in seen and c not in blocked and 1 <= c[0] <= size - 2 and 1 <= c[1] <= size - 2:
                    seen.add(c)
                    nxt.append(c)
        frontier, d = nxt, d + 1
    return float("inf")


class ScriptedLift:
    """``act(env) -> actions (N,)`` for a :class:`~avgm_arms.envs.grid.core.GridEnv` with still targets."""

    def __init__(self):
        self.plan: tuple[int, np.ndarray] | None = None

    def reset(self) -> None:
        self.plan = None

    def _choose(self, env) -> tuple[int, np.ndarray] | None:
        lo, hi = 1, env.size - 2
        taken = {tuple(p) for p in env.target_pos}
        best = None
        for c, cp in enumerate(env.target_pos):
            sides = [cp + d for d in ((0, -1), (-1, 0), (1, 0), (0, 1))]
            sides = [s for s in sides if lo <= s[0] <= hi and lo <= s[1] <= hi and tuple(s) not in taken]
            if len(sides) < min(env.k, env.n):
                continue
            # the assignment of agents to sides with the fewest total steps (agents beyond the sides wait)
            dist = np.array([[_distance(env.size, tuple(p), tuple(sd), taken) for sd in sides] for p in env.pos])
            dist = np.minimum(dist, 1000.0)  # an unreachable side only matters if k agents need it
            cost, goal = np.inf, env.pos.copy()
            for perm in itertools.permutations(range(env.n), min(env.n, len(sides))):
                c_ = sum(dist[i, j] for j, i in enumerate(perm))
                if c_ < cost:
                    cost, goal = c_, env.pos.copy()
                    for j, i in enumerate(perm):
                        goal[i] = sides[j]
            if best is None or cost < best[0]:
                best = (cost, c, goal)
        return None if best is None else (best[1], best[2])

    def act(self, env) -> np.ndarray:
        if self.plan is None:
            self.plan = self._choose(env) or (-1, env.pos.copy())
        c, goal = self.plan
        if c < 0:  # no cargo has k free sides (cargo in the corners): stay
            return np.full(env.n, _STAY)
        cargo = env.target_pos[c]
        on = np.abs(env.pos - cargo).sum(1) == 1  # every agent beside the cargo joins the lift
        actions = np.full(env.n, _STAY)
        if on.sum() >= env.k:
            aim = cargo - env.pos[on]
            attacks = env.offsets[env.attack_base :]
            actions[on] = [env.attack_base + int(np.flatnonzero((attacks == a).all(1))[0]) for a in aim]
            return actions
        cargo_cells = {tuple(p) for p in env.target_pos}
        claimed = {tuple(p) for p in env.pos}
        for i in np.flatnonzero(~(env.pos == goal).all(1)):
            others = claimed - {tuple(env.pos[i])}
            step = _first_step(env.size, tuple(env.pos[i]), tuple(goal[i]), cargo_cells | others)
            if step is None:  # blocked by teammates: route around the cargo only, wait if the cell is taken
                step = _first_step(env.size, tuple(env.pos[i]), tuple(goal[i]), cargo_cells)
            if step is not None:
                nxt = (env.pos[i][0] + step[0], env.pos[i][1] + step[1])
                if nxt not in others:
                    actions[i] = _MOVE[step]
                    claimed.discard(tuple(env.pos[i]))
                    claimed.add(nxt)
        return actions


def rollout(env, policy: ScriptedLift, seed: int) -> tuple[float, int, int]:
    """One episode; returns (return of agent_0, lifts, lone attacks)."""
    env.reset(seed=seed)
    policy.reset()
    ret, lifts, lone = 0.0, 0, 0
    while env.agents:
        acts = policy.act(env)
        _, rew, _, _, infos = env.step({a: int(x) for a, x in zip(env.possible_agents, acts)})
        ret += rew["agent_0"]
        lifts += infos["agent_0"]["n_success"]
        lone += sum(bool(infos[a]["lone_lift"]) for a in env.possible_agents)
    return ret, lifts, lone
