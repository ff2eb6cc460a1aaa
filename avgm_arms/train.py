"""Training loop, greedy evaluation and ``avgm-arms train`` / ``eval``.

The run's files (config, metrics, checkpoint, summary) are read and written by
:class:`~avgm_arms.run.RunDir`; this module decides what goes in them and when.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

from avgm_arms.buffer import ReplayBuffer
from avgm_arms.config import ConfigError, Interrupted, RunError
from avgm_arms.envs import env_from_config
from avgm_arms.envs.group import WorkerError
from avgm_arms.learners import learner_class
from avgm_arms.loggers import check_installed, open_loggers
from avgm_arms.learners.base import keep_freed_memory
from avgm_arms.run import RunConfig, RunDir, check_resume_compatible, load_config, load_run, resolve_config
from avgm_arms.runner import Runner, summarise


def default_run_dir(cfg: RunConfig) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{cfg.env['task']}__{cfg.algo}__{cfg.seed}__{stamp}"


def eval_seeds(seed: int, count: int) -> list[int]:
    """Fixed env seeds of the greedy evaluation episodes (the same every evaluation)."""
    return [int(s) for s in np.random.SeedSequence([seed, 99]).generate_state(count)]


#: what a run cost, in summary.json (wall-clock seconds; the same seed gives the same run, not the same times):
#: the whole run; collecting the training episodes (env steps and the policy's forward passes); the
#: greedy evaluations; the env steps and resets alone (of both); the learner's updates (with sampling
#: their batches); and updates per second of update time
COST_KEYS = ("wall_seconds", "collect_seconds", "eval_seconds", "env_step_seconds", "update_seconds",
             "updates_per_second")

BASE_COLUMNS = (
    "env_steps", "episodes", "updates", "epsilon", "train_return", "train_success_rate",
    "train_lone_lift_rate", "eval_return_per_agent", "eval_success_rate", "eval_lone_lift_rate",
    "buffer_success_steps", "wall_time",
)


def evaluate(learner, runner: Runner, seed: int, episodes: int) -> dict[str, float]:
    """Greedy (epsilon = 0) episodes on fixed seeds, ``len(runner.envs)`` at a time; means over episodes."""
    seeds = eval_seeds(seed, episodes)
    width = len(runner.envs)
    gen = torch.Generator().manual_seed(seed)  # unused at epsilon = 0
    stats = []
    for i in range(0, episodes, width):
        chunk = seeds[i : i + width]
        chunk += [chunk[-1]] * (width - len(chunk))
        _, st = runner.run(learner, 0.0, chunk, gen)
        stats += st[: min(width, episodes - i)]
    return summarise(stats)


class Trainer:
    """Builds envs, learner and buffer from a :class:`RunConfig` and trains in ``run_dir``."""

    def __init__(self, cfg: RunConfig, run: RunDir, resume: bool = False):
        self.cfg, self.run, self.run_dir = cfg, run, run.path
        t = cfg.train
        if t.torch_threads:
            torch.set_num_threads(t.torch_threads)
        keep_freed_memory()  # the updates' large temporaries reuse warm memory (no change to any result)
        torch.manual_seed(cfg.seed)
        env_cfg = cfg.env_model
        self.runner = Runner(partial(env_from_config, env_cfg), t.n_envs, t.physics_threads, t.env_workers)
        self.info = self.runner.info
        self.learner = learner_class(cfg.algo)(self.info, cfg)
        self.acting = None  # with async_collect: the learner whose policy acts, one round behind
        if t.async_collect:
            with torch.random.fork_rng():  # a second set of networks draws nothing from the run's streams
                self.acting = learner_class(cfg.algo)(self.info, cfg)
        self.buffer = ReplayBuffer(self.info, t.buffer_size)
        self.rng = np.random.default_rng([cfg.seed, 1])  # env reset seeds and batch sampling
        self.act_gen = torch.Generator().manual_seed(cfg.seed)  # epsilon-greedy draws
        self.env_steps = self.episodes = 0
        self.next_eval, self.next_ckpt = t.eval_interval, t.checkpoint_interval
        self.last_eval_step = -1
        self.n_evals = 0
        self.wall = 0.0
        self.seconds = {"collect": 0.0, "eval": 0.0, "update": 0.0}  # run so far (restored on resume)
        self.env_seconds_before = 0.0  # env-step seconds of the run before this process (resume)
        self.window: dict[str, list[float]] = {}
        self.last_eval: dict[str, float] = {}
        self.columns = BASE_COLUMNS[:-1] + self.learner.loss_names + ("wall_time",)
        self.saved_step: int | None = None  # env steps of the latest checkpoint
        if resume:
            self.load_checkpoint()
            self.run.cut_metrics(self.last_eval_step, self.columns)
        self.run.write_config(cfg)
        self._loggers: list | None = None

    # -- schedule -----------------------------------------------------------------------------------
    def epsilon(self) -> float:
        t = self.cfg.train
        frac = min(self.env_steps / t.epsilon_anneal_steps, 1.0)
        return t.epsilon_start + frac * (t.epsilon_finish - t.epsilon_start)

    @property
    def loggers(self) -> list:
        """train.logger's sinks besides metrics.csv, opened at the first evaluation."""
        if self._loggers is None:
            self._loggers = open_loggers(self.cfg.train.logger, self.run, self.cfg.model_dump(), self.saved_step)
        return self._loggers

    def train(self) -> dict[str, Any]:
        """Train to ``env_steps``; Ctrl-C or SIGTERM stops with a :class:`RunError` naming the checkpoint."""
        try:
            return self._train()
        except KeyboardInterrupt:
            raise Interrupted(f"interrupted at env step {self.env_steps}; {self._resume_hint()}") from None
        except WorkerError as exc:  # a killed or stopped env worker: the run stops where a kill would
            raise RunError(f"{exc} at env step {self.env_steps}; {self._resume_hint()}") from None
        finally:
            self.runner.close()
            for logger in self._loggers or []:
                logger.close()
            self._loggers = None

    def _resume_hint(self) -> str:
        at = f"its last checkpoint is at env step {self.saved_step}" if self.saved_step is not None \
            else "it had no checkpoint yet and will start again from step 0"
        return f"{at}; continue with avgm-arms train --resume {self.run_dir}"

    def _train(self) -> dict[str, Any]:
        from tqdm import tqdm

        cfg, t = self.cfg, self.cfg.train
        bar = tqdm(total=cfg.env_steps, initial=min(self.env_steps, cfg.env_steps), unit="step",
                   disable=not t.progress, dynamic_ncols=True)
        start = time.perf_counter() - self.wall
        if t.snapshots and self.env_steps == 0:
            self.run.save_snapshot(0, self.learner.state_dict())
        pool = ThreadPoolExecutor(1, thread_name_prefix="collect") if t.async_collect else None
        try:
            while self.env_steps < cfg.env_steps:
                round_start = self.env_steps
                eps = self.epsilon()
                seeds = [int(s) for s in self.rng.integers(0, 2**31 - 1, size=t.n_envs)]
                if pool is None:  # collect, then update with the new episodes in the buffer
                    self.add_episodes(*self.collect(self.learner, eps, seeds))
                    self.update()
                else:  # collect with the policy of before this round's updates while they run
                    # every network, not only the actor: MAVEN's latent policy acts too (draws z at reset)
                    self.acting.nets.load_state_dict(self.learner.nets.state_dict())
                    self.acting.updates = self.learner.updates  # which policy acted (for tests)
                    pending = pool.submit(self.collect, self.acting, eps, seeds)
                    try:
                        self.update()
                    finally:
                        collected = pending.result()  # the envs are never left stepping
                    self.add_episodes(*collected)
                self.wall = time.perf_counter() - start
                bar.update(min(self.env_steps, cfg.env_steps) - bar.n)
                if self.env_steps >= self.next_eval:
                    while self.next_eval <= self.env_steps:
                        self.next_eval += t.eval_interval
                    self.evaluate_and_log(bar)
                self.maybe_snapshot(round_start)
                if self.env_steps >= self.next_ckpt:
                    while self.next_ckpt <= self.env_steps:
                        self.next_ckpt += t.checkpoint_interval
                    self.save_checkpoint()
        finally:
            if pool is not None:
                pool.shutdown()
        bar.close()
        if self.last_eval_step != self.env_steps:
            self.evaluate_and_log(None)
        self.save_checkpoint()
        summary = {
            "algo": cfg.algo,
            "seed": cfg.seed,
            "task": cfg.env["task"],
            "env_steps": self.env_steps,
            "episodes": self.episodes,
            "updates": self.learner.updates,
            **self.cost(time.perf_counter() - start),
            **{k: self.last_eval[k] for k in ("success_rate", "return_per_agent", "lone_lift_rate")},
            "eval_episodes": t.eval_episodes,
        }
        self.run.write_summary(summary)
        return summary

    def collect(self, learner, eps: float, seeds: list[int]):
        """One episode per env by ``learner``'s policy at ``eps``; (episode arrays, stats, seconds)."""
        clock = time.perf_counter()
        data, stats = self.runner.run(learner, eps, seeds, self.act_gen)
        return data, stats, time.perf_counter() - clock

    def add_episodes(self, data, stats, seconds: float) -> None:
        self.seconds["collect"] += seconds
        self.learner.observe(data)  # what a learner takes from whole episodes (MAVEN's latent policy)
        self.buffer.add(data)
        self.env_steps += sum(s.steps for s in stats)
        self.episodes += len(stats)
        for s in stats:
            self._log("train_return", s.return_per_agent)
            self._log("train_success_rate", float(s.success))
            self._log("train_lone_lift_rate", s.lone_lift_rate)

    def update(self) -> None:
        """``updates_per_collect`` updates on batches from the buffer, once it holds ``learning_starts`` episodes."""
        t = self.cfg.train
        if len(self.buffer) < t.learning_starts:
            return
        clock = time.perf_counter()
        for _ in range(t.updates_per_collect):
            losses = self.learner.update(self.buffer.sample(t.batch_size, self.rng))
            self._check_finite(losses)
            for k, v in losses.items():
                self._log(k, v)
        self.seconds["update"] += time.perf_counter() - clock

    def cost(self, wall: float) -> dict[str, float]:
        """The run's :data:`COST_KEYS` after ``wall`` seconds of it."""
        update = self.seconds["update"]
        return {"wall_seconds": round(wall, 3), "collect_seconds": round(self.seconds["collect"], 3),
                "eval_seconds": round(self.seconds["eval"], 3), "env_step_seconds": round(self.env_seconds(), 3),
                "update_seconds": round(update, 3),
                "updates_per_second": round(self.learner.updates / update, 3) if update > 0 else 0.0}

    def env_seconds(self) -> float:
        return self.env_seconds_before + self.runner.envs.seconds

    def _check_finite(self, losses: dict[str, float]) -> None:
        bad = [k for k, v in losses.items() if not math.isfinite(v)]
        if bad:
            at = f"env step {self.saved_step}" if self.saved_step is not None else "none yet"
            raise RunError(f"{bad[0]} is {losses[bad[0]]} at update {self.learner.updates} (env step "
                           f"{self.env_steps}): the run diverged and stopped (last checkpoint: {at})")

    def _log(self, key: str, value: float) -> None:
        self.window.setdefault(key, []).append(float(value))

    # -- evaluation and metrics -----------------------------------------------------------------------
    def evaluate(self, episodes: int | None = None) -> dict[str, float]:
        return evaluate(self.learner, self.runner, self.cfg.seed, episodes or self.cfg.train.eval_episodes)

    def evaluate_and_log(self, bar) -> None:
        clock = time.perf_counter()
        ev = self.evaluate()
        self.seconds["eval"] += time.perf_counter() - clock
        self.last_eval, self.last_eval_step = ev, self.env_steps
        self.n_evals += 1
        if self.cfg.train.record_every and self.n_evals % self.cfg.train.record_every == 0:
            self.record()
        row: dict[str, Any] = {
            "env_steps": self.env_steps,
            "episodes": self.episodes,
            "updates": self.learner.updates,
            "epsilon": round(self.epsilon(), 6),
            "eval_return_per_agent": ev["return_per_agent"],
            "eval_success_rate": ev["success_rate"],
            "eval_lone_lift_rate": ev["lone_lift_rate"],
            "buffer_success_steps": self.buffer.success_steps(),
            "wall_time": round(self.wall, 3),
        }
        for k in self.columns:
            if k not in row:
                vals = self.window.get(k)
                row[k] = float(np.mean(vals)) if vals else ""
        self.window = {}
        self.run.append_metrics(row, self.columns)
        scalars = {}
        for k, v in row.items():
            if v == "" or k in ("env_steps",):
                continue
            group = "eval" if k.startswith("eval_") else "charts" if k in BASE_COLUMNS else "losses"
            scalars[f"{group}/{k}"] = v
        for logger in self.loggers:
            logger.log(scalars, self.env_steps)
        if bar is not None:
            bar.set_postfix(ret=f"{row['train_return']:.3g}" if row["train_return"] != "" else "-",
                            eval_ret=f"{ev['return_per_agent']:.3g}", success=f"{ev['success_rate']:.2f}")

    def record(self) -> None:
        """One greedy evaluation episode to ``recordings/eval_<env_steps>.rrd`` (``record_every``).

        Uses the first env with a fixed reset seed and a greedy policy: no random stream that
        training draws from is touched, so a run is the same with recording on or off.
        """
        from avgm_arms.recording import record_episodes
        from avgm_arms.rollout import LearnerPolicy

        env = self.runner.local_env()
        path = self.run_dir / "recordings" / f"eval_{self.env_steps:09d}.rrd"
        path.parent.mkdir(exist_ok=True)
        record_episodes(env, LearnerPolicy(self.learner, explain=True), path, episodes=1,
                        seed=eval_seeds(self.cfg.seed, 1)[0])

    # -- checkpoints ----------------------------------------------------------------------------------
    def maybe_snapshot(self, before: int) -> None:
        """train.snapshots: keep the learner when the round from ``before`` crossed one of the evenly spaced
        points k * env_steps / snapshots (the last: the end). They follow from the step counts alone, so
        a resumed run keeps the same ones."""
        n, total = self.cfg.train.snapshots, self.cfg.env_steps
        if n and (self.env_steps * n) // total > (before * n) // total:
            self.run.save_snapshot(self.env_steps, self.learner.state_dict())

    def save_checkpoint(self) -> None:
        state = {
            "learner": self.learner.state_dict(),
            "buffer": self.buffer.state_dict() if self.cfg.train.save_buffer else None,
            "rng": self.rng.bit_generator.state,
            "act_gen": self.act_gen.get_state(),
            "torch_rng": torch.get_rng_state(),
            "counters": {
                "env_steps": self.env_steps, "episodes": self.episodes, "next_eval": self.next_eval,
                "next_ckpt": self.next_ckpt, "last_eval_step": self.last_eval_step, "wall": self.wall,
                "n_evals": self.n_evals, "seconds": dict(self.seconds), "env_seconds": self.env_seconds(),
            },
            "window": self.window,
            "last_eval": self.last_eval,
        }
        self.run.save_checkpoint(state)
        self.saved_step = self.env_steps

    def load_checkpoint(self) -> None:
        state = self.run.load_checkpoint()
        try:
            self.learner.load_state_dict(state["learner"])
        except (RuntimeError, KeyError) as err:
            first = str(err).strip().splitlines()[-1].strip()
            raise ConfigError(f"--resume: {self.run.checkpoint} does not fit this run's {self.cfg.algo} "
                              f"networks: {first}") from None
        try:  # a checkpoint damaged inside (a foreign value in a known slot)
            if state["buffer"] is not None:
                self.buffer.load_state_dict(state["buffer"])
            self.rng.bit_generator.state = state["rng"]
            self.act_gen.set_state(state["act_gen"])
            torch.set_rng_state(state["torch_rng"])
            c = state["counters"]
            self.env_steps, self.episodes = int(c["env_steps"]), int(c["episodes"])
            self.next_eval, self.next_ckpt = int(c["next_eval"]), int(c["next_ckpt"])
            self.last_eval_step, self.wall = int(c["last_eval_step"]), float(c["wall"])
            self.n_evals = int(c.get("n_evals", 0))
            # checkpoints written before the cost figures existed: those of the run before count as 0
            self.seconds = {k: float(c.get("seconds", {}).get(k, 0.0)) for k in self.seconds}
            self.env_seconds_before = float(c.get("env_seconds", 0.0))
            self.window, self.last_eval = dict(state["window"]), dict(state["last_eval"])
        except (KeyError, TypeError, ValueError, RuntimeError) as err:
            raise ConfigError(f"--resume: {self.run.checkpoint} is damaged ({type(err).__name__}: "
                              f"{str(err).strip().splitlines()[0][:80]}); delete it to restart the run") from None
        self.saved_step = self.env_steps


def train(config: str | Path | None, overrides: list[str] = (), out: str | Path | None = None,
          resume: str | Path | None = None) -> dict[str, Any]:
    """``avgm-arms train``: a new run from ``config`` + overrides, or continue ``resume``.

    A resumed run without a checkpoint (killed before its first) starts again from step 0; a finished
    run (summary.json) without one is refused.
    """
    if resume is not None:
        if out is not None:
            raise ConfigError("--out and --resume: a resumed run stays in its directory; give one of them")
        run = RunDir.open(resume)
        saved = resolve_config(run.saved_config())
        cfg = load_config(config, overrides, base=saved.model_dump())
        check_resume_compatible(saved, cfg)
        check_installed(cfg.train.logger)
        run.lock()
        has_checkpoint = run.checkpoint.exists()
        if not has_checkpoint:
            run.restart("--resume")
        return Trainer(cfg, run, resume=has_checkpoint).train()
    if config is None:
        raise ConfigError("train: a CONFIG file or preset name is required (or --resume DIR)")
    cfg = load_config(config, overrides)
    check_installed(cfg.train.logger)  # before the run directory exists
    return Trainer(cfg, RunDir.create(out, default_run_dir(cfg))).train()


def evaluate_dir(run_dir: str | Path, episodes: int | None = None, overrides: list[str] = ()) -> dict[str, Any]:
    """``avgm-arms eval``: the greedy evaluation of a run's latest checkpoint, on its own env or, with
    ``env.<field>=value`` overrides, on another (``env.n_arms=5``: zero-shot transfer)."""
    env, learner = load_run(run_dir, overrides)
    cfg = learner.cfg
    env_cfg = env.cfg
    runner = Runner(partial(env_from_config, env_cfg), cfg.train.n_envs, cfg.train.physics_threads,
                    cfg.train.env_workers)
    try:
        result = evaluate(learner, runner, cfg.seed, episodes or cfg.train.eval_episodes)
    finally:
        runner.close()
    return {"run_dir": str(run_dir), "algo": cfg.algo, "seed": cfg.seed, "n_agents": env.info.n_agents,
            **({"env": dict(sorted(env_cfg.model_dump().items()))} if overrides else {}), **result}
