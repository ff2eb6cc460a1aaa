"""Training loop, run directory, checkpoints, metrics and greedy evaluation.

A run config (YAML) has top-level ``algo``, ``seed``, ``env_steps``, an ``env`` section (validated by
the task's own config) and the ``train`` / ``model`` / per-algorithm sections below. A run directory
holds ``config.yaml`` (the resolved config), ``metrics.csv``, TensorBoard events under ``tb/``,
``checkpoint.pt`` (written atomically) and, at the end, ``summary.json``.
"""

from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import yaml
from pydantic import Field

from avgm_arms.buffer import ReplayBuffer
from avgm_arms.config import ConfigError, StrictModel, deep_merge, load_yaml, parse_overrides, validate
from avgm_arms.envs import env_config, env_from_config
from avgm_arms.learners import ALGOS, AVGMConfig, QPLEXConfig, WQMIXConfig, learner_class
from avgm_arms.runner import Runner, summarise


class TrainSection(StrictModel):
    """How to collect, update, evaluate and save."""

    n_envs: int = Field(8, ge=1, description="environments stepped together (one batched forward per step)")
    batch_size: int = Field(32, ge=1, description="episodes per update (PyMARL practice; the paper says 100)")
    buffer_size: int = Field(2000, ge=1, description="replay capacity in episodes")
    updates_per_collect: int = Field(1, ge=0, description="updates after each collection of n_envs episodes")
    learning_starts: int = Field(32, ge=1, description="episodes in the buffer before updates begin")
    lr: float = Field(5e-4, gt=0, description="learning rate of every optimiser")
    optimizer: Literal["rmsprop", "adam"] = "rmsprop"
    rmsprop_alpha: float = Field(0.99, gt=0, lt=1)
    optim_eps: float = Field(1e-5, gt=0)
    gamma: float = Field(0.99, ge=0, le=1, description="discount")
    epsilon_start: float = Field(1.0, ge=0, le=1)
    epsilon_finish: float = Field(0.05, ge=0, le=1)
    epsilon_anneal_steps: int = Field(50_000, ge=1, description="env steps of the linear epsilon decay")
    target_update_interval: int = Field(200, ge=1, description="updates between hard target copies "
                                        "(the paper: every 200 episodes)")
    grad_norm_clip: float = Field(10.0, gt=0)
    double_q: bool = Field(True, description="value baselines pick the next action with the online net")
    eval_interval: int = Field(5_000, ge=1, description="env steps between greedy evaluations (metrics rows)")
    eval_episodes: int = Field(32, ge=1, description="greedy episodes per evaluation")
    checkpoint_interval: int = Field(20_000, ge=1, description="env steps between checkpoints")
    save_buffer: bool = Field(True, description="checkpoints hold the replay buffer (exact resume)")
    record_every: int = Field(0, ge=0, description="record an evaluation episode every k evaluations (0: off)")
    progress: bool = Field(True, description="show a progress bar")
    torch_threads: int = Field(1, ge=0, description="torch CPU threads (0: torch's default); "
                               "these small networks run fastest on one")


class ModelSection(StrictModel):
    """Network sizes shared by every algorithm."""

    hidden: int = Field(64, ge=2, description="agent networks' hidden size (the last layer is hidden/2)")
    rnn: bool = Field(False, description="a GRU over the history (tau_i) instead of the second layer")
    agent_id: bool = Field(False, description="append a one-hot agent id to the observation")
    mixer_embed: int = Field(32, ge=1, description="mixing network embedding")
    hypernet_embed: int = Field(64, ge=1, description="hypernetwork hidden size")


class RunConfig(StrictModel):
    """A whole training run."""

    algo: str = Field(description=f"one of: {', '.join(ALGOS)}")
    seed: int = Field(0, ge=0, description="seeds torch, numpy and every env reset")
    env_steps: int = Field(20_000, ge=1, description="training budget in environment (macro-)steps")
    env: dict[str, Any] = Field(description="the task's config; must name its task")
    train: TrainSection = TrainSection()
    model: ModelSection = ModelSection()
    avgm: AVGMConfig = AVGMConfig()
    wqmix: WQMIXConfig = WQMIXConfig()
    qplex: QPLEXConfig = QPLEXConfig()


def resolve_config(data: dict[str, Any]) -> RunConfig:
    """Validate a run config dict; the env section is validated and filled with its defaults."""
    if "algo" in data:
        learner_class(str(data["algo"]))
    cfg = validate(RunConfig, data)
    cfg.env = env_config(cfg.env).model_dump()
    return cfg


def load_config(path: str | Path | None, overrides: list[str] = (), base: dict | None = None) -> RunConfig:
    data = dict(base or {})
    if path is not None:
        data = deep_merge(data, load_yaml(path))
    return resolve_config(deep_merge(data, parse_overrides(list(overrides))))


def atomic_save(obj: Any, path: Path) -> None:
    """torch.save to a temporary file in the same directory, then os.replace (atomic on POSIX)."""
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def atomic_write_text(text: str, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def default_run_dir(cfg: RunConfig) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{cfg.env['task']}__{cfg.algo}__{cfg.seed}__{stamp}"


def eval_seeds(seed: int, count: int) -> list[int]:
    """Fixed env seeds of the greedy evaluation episodes (the same every evaluation)."""
    return [int(s) for s in np.random.SeedSequence([seed, 99]).generate_state(count)]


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

    def __init__(self, cfg: RunConfig, run_dir: Path | str, resume: bool = False):
        self.cfg, self.run_dir = cfg, Path(run_dir)
        t = cfg.train
        if t.torch_threads:
            torch.set_num_threads(t.torch_threads)
        torch.manual_seed(cfg.seed)
        env_cfg = env_config(cfg.env)
        self.runner = Runner(lambda: env_from_config(env_cfg), t.n_envs)
        self.info = self.runner.info
        self.learner = learner_class(cfg.algo)(self.info, cfg)
        self.buffer = ReplayBuffer(self.info, t.buffer_size)
        self.rng = np.random.default_rng([cfg.seed, 1])  # env reset seeds and batch sampling
        self.act_gen = torch.Generator().manual_seed(cfg.seed)  # epsilon-greedy draws
        self.env_steps = self.episodes = 0
        self.next_eval, self.next_ckpt = t.eval_interval, t.checkpoint_interval
        self.last_eval_step = -1
        self.n_evals = 0
        self.wall = 0.0
        self.window: dict[str, list[float]] = {}
        self.last_eval: dict[str, float] = {}
        self.columns = BASE_COLUMNS[:-1] + self.learner.loss_names + ("wall_time",)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if resume:
            self.load_checkpoint()
        atomic_write_text(yaml.safe_dump(cfg.model_dump(), sort_keys=False), self.run_dir / "config.yaml")
        self._writer = None

    # -- schedule -----------------------------------------------------------------------------------
    def epsilon(self) -> float:
        t = self.cfg.train
        frac = min(self.env_steps / t.epsilon_anneal_steps, 1.0)
        return t.epsilon_start + frac * (t.epsilon_finish - t.epsilon_start)

    @property
    def writer(self):
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.run_dir / "tb"))
        return self._writer

    def train(self) -> dict[str, Any]:
        from tqdm import tqdm

        cfg, t = self.cfg, self.cfg.train
        bar = tqdm(total=cfg.env_steps, initial=min(self.env_steps, cfg.env_steps), unit="step",
                   disable=not t.progress, dynamic_ncols=True)
        start = time.perf_counter() - self.wall
        while self.env_steps < cfg.env_steps:
            eps = self.epsilon()
            seeds = [int(s) for s in self.rng.integers(0, 2**31 - 1, size=t.n_envs)]
            data, stats = self.runner.run(self.learner, eps, seeds, self.act_gen)
            self.buffer.add(data)
            steps = sum(s.steps for s in stats)
            self.env_steps += steps
            self.episodes += len(stats)
            for s in stats:
                self._log("train_return", s.return_per_agent)
                self._log("train_success_rate", float(s.success))
                self._log("train_lone_lift_rate", s.lone_lift_rate)
            if len(self.buffer) >= t.learning_starts:
                for _ in range(t.updates_per_collect):
                    losses = self.learner.update(self.buffer.sample(t.batch_size, self.rng))
                    for k, v in losses.items():
                        self._log(k, v)
            self.wall = time.perf_counter() - start
            bar.update(min(self.env_steps, cfg.env_steps) - bar.n)
            if self.env_steps >= self.next_eval:
                while self.next_eval <= self.env_steps:
                    self.next_eval += t.eval_interval
                self.evaluate_and_log(bar)
            if self.env_steps >= self.next_ckpt:
                while self.next_ckpt <= self.env_steps:
                    self.next_ckpt += t.checkpoint_interval
                self.save_checkpoint()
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
            "wall_seconds": round(time.perf_counter() - start, 3),
            **{k: self.last_eval[k] for k in ("success_rate", "return_per_agent", "lone_lift_rate")},
            "eval_episodes": t.eval_episodes,
        }
        atomic_write_text(json.dumps(summary, indent=2) + "\n", self.run_dir / "summary.json")
        if self._writer is not None:
            self._writer.close()
        return summary

    def _log(self, key: str, value: float) -> None:
        self.window.setdefault(key, []).append(float(value))

    # -- evaluation and metrics -----------------------------------------------------------------------
    def evaluate(self, episodes: int | None = None) -> dict[str, float]:
        return evaluate(self.learner, self.runner, self.cfg.seed, episodes or self.cfg.train.eval_episodes)

    def evaluate_and_log(self, bar) -> None:
        ev = self.evaluate()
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
        path = self.run_dir / "metrics.csv"
        new = not path.exists()
        with path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns)
            if new:
                w.writeheader()
            w.writerow(row)
        for k, v in row.items():
            if v == "" or k in ("env_steps",):
                continue
            group = "eval" if k.startswith("eval_") else "charts" if k in BASE_COLUMNS else "losses"
            self.writer.add_scalar(f"{group}/{k}", v, self.env_steps)
        if bar is not None:
            bar.set_postfix(ret=f"{row['train_return']:.3g}" if row["train_return"] != "" else "-",
                            eval_ret=f"{ev['return_per_agent']:.3g}", success=f"{ev['success_rate']:.2f}")

    def record(self) -> None:
        """One greedy evaluation episode to ``recordings/eval_<env_steps>.rrd`` (``record_every``).

        Uses the first env with a fixed reset seed and a greedy policy: no random stream that
        training draws from is touched, so a run is the same with recording on or off.
        """
        from avgm_arms.recording import record_episodes
        from avgm_arms.recording.sources import GreedyPolicy

        env = self.runner.envs[0]
        path = self.run_dir / "recordings" / f"eval_{self.env_steps:09d}.rrd"
        path.parent.mkdir(exist_ok=True)
        record_episodes(env, GreedyPolicy(env, self.learner), path, episodes=1,
                        seed=eval_seeds(self.cfg.seed, 1)[0])

    # -- checkpoints ----------------------------------------------------------------------------------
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
                "n_evals": self.n_evals,
            },
            "window": self.window,
            "last_eval": self.last_eval,
        }
        atomic_save(state, self.run_dir / "checkpoint.pt")

    def load_checkpoint(self) -> None:
        path = self.run_dir / "checkpoint.pt"
        if not path.is_file():
            raise ConfigError(f"no checkpoint in {self.run_dir} (expected {path.name})")
        state = torch.load(path, weights_only=False)
        self.learner.load_state_dict(state["learner"])
        if state["buffer"] is not None:
            self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        self.act_gen.set_state(state["act_gen"])
        torch.set_rng_state(state["torch_rng"])
        c = state["counters"]
        self.env_steps, self.episodes = c["env_steps"], c["episodes"]
        self.next_eval, self.next_ckpt = c["next_eval"], c["next_ckpt"]
        self.last_eval_step, self.wall = c["last_eval_step"], c["wall"]
        self.n_evals = c.get("n_evals", 0)
        self.window, self.last_eval = state["window"], state["last_eval"]


def train(config: str | Path | None, overrides: list[str] = (), out: str | Path | None = None,
          resume: str | Path | None = None) -> dict[str, Any]:
    """``avgm-arms train``: a new run from ``config`` + overrides, or continue ``resume``."""
    if resume is not None:
        run_dir = Path(resume)
        saved = run_dir / "config.yaml"
        if not saved.is_file():
            raise ConfigError(f"--resume: {run_dir} holds no config.yaml")
        cfg = load_config(config, overrides, base=load_yaml(saved))
        return Trainer(cfg, run_dir, resume=True).train()
    if config is None:
        raise ConfigError("train: a CONFIG file is required (or --resume DIR)")
    cfg = load_config(config, overrides)
    run_dir = Path(out) if out is not None else default_run_dir(cfg)
    if (run_dir / "checkpoint.pt").exists():
        raise ConfigError(f"--out: {run_dir} already holds a run; use --resume {run_dir} to continue it")
    return Trainer(cfg, run_dir).train()


def load_run(run_dir: str | Path) -> tuple[Any, Any]:
    """A run directory's (env, learner) with the learner restored from its latest checkpoint."""
    run_dir = Path(run_dir)
    saved = run_dir / "config.yaml"
    if not saved.is_file():
        raise ConfigError(f"{run_dir} holds no config.yaml (not a run directory)")
    cfg = resolve_config(load_yaml(saved))
    env = env_from_config(env_config(cfg.env))
    learner = learner_class(cfg.algo)(env.info, cfg)
    path = run_dir / "checkpoint.pt"
    if not path.is_file():
        raise ConfigError(f"no checkpoint in {run_dir} (expected {path.name})")
    try:
        learner.load_state_dict(torch.load(path, weights_only=False)["learner"])
    except RuntimeError as err:  # e.g. a checkpoint written by another version of the networks
        first = str(err).strip().splitlines()[-1].strip()
        raise ConfigError(f"{path} does not match this version's {cfg.algo} networks: {first}") from None
    return env, learner


def evaluate_dir(run_dir: str | Path, episodes: int | None = None) -> dict[str, Any]:
    """``avgm-arms eval``: the greedy evaluation of a run's latest checkpoint."""
    env, learner = load_run(run_dir)
    cfg = learner.cfg
    env_cfg = env.cfg
    runner = Runner(lambda: env_from_config(env_cfg), cfg.train.n_envs)
    result = evaluate(learner, runner, cfg.seed, episodes or cfg.train.eval_episodes)
    return {"run_dir": str(run_dir), "algo": cfg.algo, "seed": cfg.seed, **result}
