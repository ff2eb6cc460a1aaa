"""The run configuration and the run directory: the one place that reads and writes a run's files.

A run config (YAML) has top-level ``algo``, ``seed``, ``env_steps``, an ``env`` section (validated by
the task's own config), the shared ``train`` / ``model`` sections and one section per algorithm with
options (``learner.config_key``). A run directory holds

    config.yaml     the resolved config and, under ``provenance``, where and with what it ran
    metrics.csv     one row per greedy evaluation (appended; cut back to the checkpoint on resume)
    tb/             TensorBoard events (a resume purges the steps after its checkpoint)
    checkpoint.pt   learner, buffer, random streams and counters (atomic)
    snapshots/      with train.snapshots: the learner alone at evenly spaced steps (learner_<env_steps>.pt)
    summary.json    the final evaluation and the provenance (atomic), once the run has finished
    .lock           held by the one process writing the directory

Every file a user reads is written to a temporary name and renamed, or appended and cut back on
resume, so a kill at any moment leaves no torn file and no duplicate row.
"""

from __future__ import annotations

import csv
import dataclasses
import errno
import fcntl
import json
import os
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import torch
import yaml
from pydantic import Field, PrivateAttr

from avgm_arms.config import (ConfigError, ModelSection, RunError, StrictModel, TrainSection, deep_merge,
                              env_overrides, load_config_file, load_yaml, parse_overrides, validate)
from avgm_arms.envs import env_config, env_from_config
from avgm_arms.learners import ALGOS, AVGMConfig, QPLEXConfig, WQMIXConfig, learner_class
from avgm_arms.learners import QPDConfig
from avgm_arms.learners import ShapleyConfig
from avgm_arms.learners import QTRANConfig
from avgm_arms.learners import MAVENConfig
from avgm_arms.learners.base import resolve_device

CHECKPOINT_FORMAT = "avgm-arms checkpoint 1"
SNAPSHOT_FORMAT = "avgm-arms learner snapshot 1"
#: what every checkpoint holds (RunDir.save_checkpoint; older ones lack only "format")
CHECKPOINT_KEYS = {"learner", "buffer", "rng", "act_gen", "torch_rng", "counters", "window", "last_eval"}
#: packages whose versions every run records
PACKAGES = ("avgm-arms", "torch", "numpy", "mujoco", "magent2", "pettingzoo", "gymnasium", "rerun-sdk")


class RunConfig(StrictModel):
    """A whole training run."""

    algo: str = Field(description=f"one of: {', '.join(ALGOS)}")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="seeds torch, numpy and every env reset")
    env_steps: int = Field(20_000, ge=1, description="training budget in environment (macro-)steps")
    env: dict[str, Any] = Field(description="the task's config; must name its task")
    train: TrainSection = TrainSection()
    model: ModelSection = ModelSection()
    avgm: AVGMConfig = AVGMConfig()
    wqmix: WQMIXConfig = WQMIXConfig()
    qplex: QPLEXConfig = QPLEXConfig()
    qpd: QPDConfig = QPDConfig()
    shapley: ShapleyConfig = ShapleyConfig()
    qtran: QTRANConfig = QTRANConfig()
    maven: MAVENConfig = MAVENConfig()
    provenance: dict[str, Any] | None = Field(
        None, description="written by train (commit, versions, machine); ignored when read back")
    _env_model: StrictModel | None = PrivateAttr(None)

    @property
    def env_model(self) -> StrictModel:
        """The env section as its task's validated config (validated once, by :func:`resolve_config`)."""
        if self._env_model is None or self._env_model.model_dump() != self.env:  # env reassigned
            self._env_model = env_config(self.env)
        return self._env_model


# options added with a default other than the behaviour before them: (section, key) -> that behaviour,
# for reading the config.yaml of runs written before the option existed
LEGACY_VALUES = {("avgm", "alone_net"): "shared"}


def resolve_config(data: dict[str, Any]) -> RunConfig:
    """Validate a run config dict; the env section is validated and filled with its defaults."""
    if "algo" in data:
        learner_class(data["algo"] if isinstance(data["algo"], str) else repr(data["algo"]))
    elif isinstance(data.get("env"), dict):  # an env config (rollout, record) given to train
        raise ConfigError(f"algo: missing (an env-only config?); add algo=NAME, one of: {', '.join(ALGOS)}")
    data = {k: v for k, v in data.items() if k != "provenance"}
    cfg = validate(RunConfig, data)
    env = env_config(cfg.env)
    cfg.env = env.model_dump()
    cfg._env_model = env
    return cfg


def load_config(path: str | Path | None, overrides: list[str] = (), base: dict | None = None) -> RunConfig:
    """The run config of a file or preset name (its ``extends`` resolved) over ``base``, then ``overrides``."""
    data = dict(base or {})
    if path is not None:
        data = deep_merge(data, load_config_file(path))
    return resolve_config(deep_merge(data, parse_overrides(list(overrides))))


# -- provenance -------------------------------------------------------------------------------------
def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=Path(__file__).resolve().parent, capture_output=True,
                             text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _cpu_model() -> str:
    """The CPU's model name (Linux's /proc/cpuinfo, else what platform knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance(device: str = "cpu") -> dict[str, Any]:
    """Commit (and whether the tree had uncommitted changes), package versions, machine."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "commit": _git("rev-parse", "HEAD"),
        "dirty": None if status is None else bool(status),
        "python": platform.python_version(),
        "versions": versions,
        "cpu_count": os.cpu_count(),
        # a seed's numbers hold on one CPU kind: torch picks its kernels by instruction set (AVX2, AVX-512)
        "cpu": _cpu_model(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "device": device,
        "torch_threads": torch.get_num_threads(),
        "platform": platform.platform(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "argv": sys.argv,
    }


# -- atomic writes ----------------------------------------------------------------------------------
def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _replace_atomically(path: Path, write) -> None:
    """``write(tmp)``, then rename over ``path``; a failed write (a full disk) keeps the old file."""
    tmp = _tmp(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    except (OSError, RuntimeError) as exc:  # torch.save reports a short write as RuntimeError
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc).strip().splitlines()[0]
        raise RunError(f"could not write {path} ({why}); the previous {path.name} is kept") from None
    finally:
        tmp.unlink(missing_ok=True)  # gone after the rename; removed if the write failed


def atomic_write_text(text: str, path: Path) -> None:
    _replace_atomically(Path(path), lambda tmp: tmp.write_text(text))


def atomic_save(obj: Any, path: Path) -> None:
    """torch.save to a temporary file in the same directory, then os.replace (atomic on POSIX)."""
    _replace_atomically(Path(path), lambda tmp: torch.save(obj, tmp))


def _torch_load(path: Path, what: str, hint: str = "") -> Any:
    """torch.load on the CPU; a torn, empty or foreign file (pickle, zip and torch errors alike) is one line."""
    try:
        return torch.load(path, weights_only=False, map_location="cpu")
    except Exception as exc:
        raise ConfigError(f"{path} is not a readable {what} ({type(exc).__name__}){hint}") from None


def read_checkpoint(path: Path) -> dict[str, Any]:
    """A checkpoint written by :meth:`RunDir.save_checkpoint`; anything else is a one-line error."""
    if not path.is_file():
        raise ConfigError(f"no checkpoint in {path.parent} (expected {path.name})")
    state = _torch_load(path, "checkpoint", "; it may be damaged: delete it to restart the run")
    learner = state.get("learner") if isinstance(state, dict) else None
    if (not isinstance(state, dict) or not CHECKPOINT_KEYS <= state.keys() or state.get("format", CHECKPOINT_FORMAT)
            != CHECKPOINT_FORMAT or not isinstance(learner, dict) or "nets" not in learner):
        raise ConfigError(f"{path} is not an avgm-arms checkpoint of this version")
    return state


# -- the run directory ------------------------------------------------------------------------------
def _check_creatable(path: Path, flag: str) -> None:
    """``path`` can be a directory of ours: not a file, not under a file, writable."""
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{flag}: '{path}' is a file, not a directory")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{flag}: '{path}' lies under '{parent}', which is a file")
            target = path if path.exists() else parent
            if not os.access(target, os.W_OK | os.X_OK):
                raise ConfigError(f"{flag}: '{target}' is not writable")
            return


class RunBusy(ConfigError):
    """The run directory is locked by another live process."""


class RunDir:
    """One run's directory, locked for writing by this process. Open with :meth:`create` or :meth:`open`."""

    OWN = ("config.yaml", "metrics.csv", "summary.json", "checkpoint.pt", "tb", "recordings", "snapshots", ".lock")

    def __init__(self, path: Path):
        try:
            str(path).encode("utf-8")
        except UnicodeEncodeError:
            raise ConfigError(f"run directory {str(path)!r}: the path is not valid UTF-8") from None
        self.path = Path(path)
        self._lock_file = None

    # -- opening ------------------------------------------------------------------------------------
    @classmethod
    def create(cls, path: str | Path | None, default: Path) -> RunDir:
        """A new run in ``path`` (``--out``) or a fresh folder named after ``default``.

        An existing run with a checkpoint is refused (``--resume`` continues it); a run killed
        before its first checkpoint (no summary.json) is started again; a finished run without its
        checkpoint and a folder of other files are refused.
        """
        if path is None:
            return cls._fresh(default)
        run = cls(Path(path))
        _check_creatable(run.path, "--out")
        if run.path.is_dir():
            names = {p.name for p in run.path.iterdir()}
            foreign = sorted(names - set(cls.OWN))
            if foreign or (names - {".lock"} and not run.is_ours()):
                raise ConfigError(f"--out: {run.path} holds files that are not an avgm-arms run "
                                  f"({', '.join(foreign[:3]) or 'no config.yaml of a run'}); choose a new directory")
        try:
            run.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--out: cannot create '{run.path}' ({exc.strerror})") from None
        run.lock()
        if run.checkpoint.exists():
            raise ConfigError(f"--out: {run.path} already holds a run; use --resume {run.path} to continue it")
        run.restart("--out")  # a run killed before its first checkpoint starts again from nothing
        return run

    @classmethod
    def _fresh(cls, default: Path) -> RunDir:
        default.parent.mkdir(parents=True, exist_ok=True)
        for k in range(1, 1000):
            path = default if k == 1 else default.with_name(f"{default.name}-{k}")
            try:
                path.mkdir()
            except FileExistsError:
                continue
            run = cls(path)
            run.lock()
            return run
        raise ConfigError(f"--out: could not find a free run directory next to {default}")

    @classmethod
    def open(cls, path: str | Path, flag: str = "--resume") -> RunDir:
        """An existing run (``--resume``, ``eval``, ``record``): it must hold a config.yaml."""
        run = cls(Path(path))
        if not run.path.is_dir():
            raise ConfigError(f"{flag}: '{run.path}' is not a directory")
        if not run.config_path.is_file():
            raise ConfigError(f"{flag}: {run.path} holds no config.yaml (not a run directory)")
        return run

    def lock(self) -> None:
        """Hold ``.lock`` for the life of this process: a second writer gets a one-line error. The
        files of a run must be files of its own, not links to others (a write would go there)."""
        links = sorted(name for name in self.OWN if (self.path / name).is_symlink())
        if links:
            raise ConfigError(f"{self.path}/{links[0]} is a link; a run writes only files of its own")
        try:  # O_NOFOLLOW: a .lock that is a link must not truncate what it points to
            fd = os.open(self.path / ".lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
            f = os.fdopen(fd, "r+")
        except OSError as exc:
            raise ConfigError(f"{self.path}/.lock: cannot open it ({exc.strerror}); remove it if no "
                              "training runs there") from None
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            f.close()
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                pid = self.writer_pid()
                raise RunBusy(f"{self.path} is being written by another avgm-arms train"
                              f"{f' (pid {pid})' if pid else ''}; wait for it or choose another --out") from None
            raise
        f.seek(0), f.truncate(), f.write(f"{os.getpid()}\n"), f.flush()
        self._lock_file = f
        # whoever wrote a temporary file here held this lock and is gone: its file is a torn leftover
        for name in self.OWN:
            for tmp in self.path.glob(f".{name}.*.tmp"):
                if tmp.name[len(name) + 2:-4].isdigit():
                    tmp.unlink(missing_ok=True)

    def writer_pid(self) -> int | None:
        """The pid a writer recorded in ``.lock`` (None when unreadable)."""
        try:
            text = (self.path / ".lock").read_text().strip()
        except (OSError, UnicodeDecodeError):
            return None
        return int(text) if text.isdigit() else None

    def held_elsewhere(self) -> int | None:
        """The pid of another live process writing this run (0 if it left no pid), else None. Tries
        the lock without taking it for long and without writing to the folder."""
        try:
            fd = os.open(self.path / ".lock", os.O_RDONLY | os.O_NOFOLLOW)
        except OSError:
            return None  # no lock file: nobody writes here
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                return self.writer_pid() or 0
            raise
        finally:
            os.close(fd)  # closing releases the lock if it was taken
        return None

    def restart(self, flag: str) -> None:
        """Start a run without a checkpoint again from nothing; one that has finished is refused (its
        metrics and summary would be replaced by a new run from step 0)."""
        summary = self.path / "summary.json"
        if summary.exists():
            try:
                steps = f"{int(json.loads(summary.read_text(encoding='utf-8'))['env_steps'])} env steps"
            except (OSError, ValueError, KeyError, TypeError):
                steps = "an unreadable summary"
            raise ConfigError(f"{flag}: {self.path} holds a finished run (summary.json, {steps}) but no "
                              "checkpoint.pt, so it cannot be continued and is kept as it is; "
                              "train into a new --out")
        self.clear()

    def clear(self) -> None:
        """Remove what an unfinished run without a checkpoint left (rows and events from step 0)."""
        import shutil

        for name in ("metrics.csv", "summary.json"):
            (self.path / name).unlink(missing_ok=True)
        shutil.rmtree(self.path / "tb", ignore_errors=True)
        shutil.rmtree(self.snapshot_dir, ignore_errors=True)

    def is_ours(self) -> bool:
        """Written by ``avgm-arms train``: its config.yaml carries the provenance train writes."""
        try:
            data = load_yaml(self.config_path)
        except ConfigError:
            return False
        return isinstance(data.get("provenance"), dict) and "algo" in data and "env" in data

    # -- files ----------------------------------------------------------------------------------------
    @property
    def config_path(self) -> Path:
        return self.path / "config.yaml"

    @property
    def checkpoint(self) -> Path:
        return self.path / "checkpoint.pt"

    @property
    def metrics(self) -> Path:
        return self.path / "metrics.csv"

    def saved_config(self) -> dict[str, Any]:
        """The run's config.yaml; an option the run's code did not have yet gets the value that code used."""
        data = load_yaml(self.config_path)
        for (section, key), value in LEGACY_VALUES.items():
            if isinstance(data.get(section), dict) and key not in data[section]:
                data[section][key] = value
        return data

    def write_config(self, cfg: RunConfig) -> None:
        data = cfg.model_dump()
        device = resolve_device(cfg.train.device)
        self.device = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
        self.provenance = data["provenance"] = provenance(self.device)
        atomic_write_text(yaml.safe_dump(data, sort_keys=False), self.config_path)

    def write_summary(self, summary: dict[str, Any]) -> None:
        # the commit and versions this process started with (config.yaml's), not those at the end: the
        # checkout may move while a run trains
        prov = getattr(self, "provenance", None) or provenance(getattr(self, "device", "cpu"))
        prov = {**prov, "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        text = json.dumps({**summary, "provenance": prov}, indent=2, allow_nan=False)
        atomic_write_text(text + "\n", self.path / "summary.json")

    def append_metrics(self, row: dict[str, Any], columns: tuple[str, ...]) -> None:
        """Append one row (the header first into a new or empty file); a failed write stops the run
        and a resume cuts whatever it left."""
        try:
            new = not self.metrics.exists() or self.metrics.stat().st_size == 0
            with self.metrics.open("a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=columns)
                if new:
                    w.writeheader()
                w.writerow(row)
        except OSError as exc:
            raise RunError(f"could not append to {self.metrics} ({exc.strerror or exc}); --resume "
                           f"{self.path} continues from the last checkpoint (from step 0 if there is none)") from None

    def cut_metrics(self, last_step: int, columns: tuple[str, ...]) -> None:
        """Keep the header and the whole rows up to ``last_step`` (the checkpoint a resume starts
        from): rows written after it, and a row torn by a kill or a full disk, go."""
        if not self.metrics.exists():
            return
        try:
            lines = self.metrics.read_text(encoding="utf-8").splitlines(keepends=True)
        except UnicodeDecodeError:
            raise ConfigError(f"{self.metrics} is damaged (not text); move it away to resume") from None
        if not lines or not lines[0].endswith("\n"):
            self.metrics.unlink()  # empty or a torn header: rewritten by the next row
            return
        header = next(csv.reader([lines[0]]))
        if tuple(header) != tuple(columns):
            raise ConfigError(f"{self.metrics} does not hold this run's metrics (another header); "
                              "move it away to resume")
        width = len(header)
        keep = [lines[0]]
        for line in lines[1:]:
            cells = next(csv.reader([line]), [])
            if not line.endswith("\n") or len(cells) != width:
                break  # torn: it and anything after it are not whole rows
            try:
                if float(cells[0]) > last_step:
                    break
            except ValueError:
                break
            keep.append(line)
        if len(keep) < len(lines):
            atomic_write_text("".join(keep), self.metrics)

    def tensorboard(self, purge_after: int | None = None):
        """A SummaryWriter; after a resume, TensorBoard hides the events past the checkpoint."""
        from torch.utils.tensorboard import SummaryWriter

        purge = None if purge_after is None else purge_after + 1
        return SummaryWriter(str(self.path / "tb"), purge_step=purge)

    def save_checkpoint(self, state: dict[str, Any]) -> None:
        atomic_save({"format": CHECKPOINT_FORMAT, **state}, self.checkpoint)

    def load_checkpoint(self) -> dict[str, Any]:
        return read_checkpoint(self.checkpoint)

    @property
    def snapshot_dir(self) -> Path:
        return self.path / "snapshots"

    def save_snapshot(self, env_steps: int, learner_state: dict[str, Any]) -> None:
        self.snapshot_dir.mkdir(exist_ok=True)
        atomic_save({"format": SNAPSHOT_FORMAT, "env_steps": env_steps, "learner": learner_state},
                    self.snapshot_dir / f"learner_{env_steps:09d}.pt")

    def snapshots(self) -> list[tuple[int, Path]]:
        """(env steps, file) of every kept snapshot, in training order."""
        steps = ((p.stem.removeprefix("learner_"), p) for p in self.snapshot_dir.glob("learner_*.pt"))
        return sorted((int(step), p) for step, p in steps if step.isdigit())


def check_resume_compatible(saved: RunConfig, new: RunConfig) -> None:
    """A resumed run keeps its networks: ``algo``, ``model``, the algorithm's options and the task's
    shape cannot change (the budget, schedule and reward may)."""
    if new.algo != saved.algo:
        raise ConfigError(f"--resume: algo cannot change (the run is {saved.algo}, got {new.algo}); "
                          "start a new run with --out")
    key = learner_class(saved.algo).config_key
    fixed = ["model"] + ([key] if key else [])
    for section in fixed:
        old, now = getattr(saved, section).model_dump(), getattr(new, section).model_dump()
        changed = sorted(k for k in old if old[k] != now[k])
        if changed:
            raise ConfigError(f"--resume: {section}.{changed[0]} cannot change ({old[changed[0]]!r} -> "
                              f"{now[changed[0]]!r}): the checkpoint's networks depend on it")
    if saved.env["task"] != new.env["task"]:
        raise ConfigError(f"--resume: env.task cannot change ({saved.env['task']!r} -> {new.env['task']!r})")
    if new.env != saved.env:  # what the networks and the replay buffer are sized by must stay
        before, after = (dataclasses.asdict(env_from_config(c.env_model).info) for c in (saved, new))
        changed = [k for k in before if before[k] != after[k]]
        if changed:
            fields = ", ".join(sorted(k for k in new.env if new.env[k] != saved.env.get(k)))
            raise ConfigError(f"--resume: env.{fields} changes the task's {changed[0]} ({before[changed[0]]!r} "
                              f"-> {after[changed[0]]!r}); the checkpoint's networks and replay buffer "
                              "depend on it")


#: train settings that decide where and how fast a run computes, not its numbers
RUNTIME_KEYS = ("train.progress", "train.physics_threads", "train.env_workers", "train.torch_threads", "train.device")


def _flat(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out = {}
    for key, value in data.items():
        if isinstance(value, dict) and value:
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def config_changes(saved: RunConfig, new: RunConfig) -> list[str]:
    """``key (old -> new)`` for every resolved value that differs between a run's config and another,
    except ``env_steps`` (a budget may grow) and the :data:`RUNTIME_KEYS`."""
    before, after = (_flat({k: v for k, v in c.model_dump().items() if k != "provenance"}) for c in (saved, new))
    skip = {"env_steps", *RUNTIME_KEYS}
    keys = sorted((before.keys() | after.keys()) - skip)
    return [f"{k} ({before.get(k)!r} -> {after.get(k)!r})" for k in keys if before.get(k) != after.get(k)]


def read_snapshot(path: Path) -> dict[str, Any]:
    """A learner snapshot written by :meth:`RunDir.save_snapshot`; anything else is a one-line error."""
    state = _torch_load(path, "snapshot")
    if not isinstance(state, dict) or state.get("format") != SNAPSHOT_FORMAT or "learner" not in state:
        raise ConfigError(f"{path} is not an avgm-arms learner snapshot of this version")
    return state


def load_run(run_dir: str | Path, overrides: list[str] = (), snapshot: int | None = None) -> tuple[Any, Any]:
    """A run directory's (env, learner) with the learner restored from its latest checkpoint, or from
    its snapshot at env step ``snapshot`` (``train.snapshots``).

    ``overrides`` (``env.n_arms=5`` ...) build another env for the trained policy (zero-shot transfer):
    the agents share one network, so any agent count works as long as each agent's observation and
    actions keep their sizes and no agent-id input ties the network to the trained count.
    """
    run = RunDir.open(run_dir, flag="RUN")
    cfg = resolve_config(run.saved_config())
    trained_env = env_from_config(cfg.env_model)
    learner = learner_class(cfg.algo)(trained_env.info, cfg)
    if snapshot is None:
        source, state = run.checkpoint, run.load_checkpoint()
    else:
        kept = dict(run.snapshots())
        if snapshot not in kept:
            have = ", ".join(map(str, kept)) or "none (train with train.snapshots=10)"
            raise ConfigError(f"snapshot: {run.path} has no snapshot at env step {snapshot}; it has {have}")
        source, state = kept[snapshot], read_snapshot(kept[snapshot])
    try:
        learner.load_state_dict(state["learner"])
    except (RuntimeError, KeyError) as err:  # a checkpoint written by another version of the networks
        first = str(err).strip().splitlines()[-1].strip()
        raise ConfigError(f"{source} does not match this version's {cfg.algo} networks: {first}") from None
    changes = env_overrides(overrides, "RUN")
    if not changes:
        return trained_env, learner
    if changes.get("task", cfg.env["task"]) != cfg.env["task"]:
        raise ConfigError(f"env.task: a trained run plays its own task ({cfg.env['task']}); "
                          "other env fields may change")
    env = env_from_config(env_config(deep_merge(cfg.env, changes)))
    check_transfer(trained_env.info, env.info, cfg)
    return env, learner


def check_transfer(trained, target, cfg: RunConfig) -> None:
    """Refuse, in one line, an env whose agents the trained networks cannot act for."""
    where = f"the run was trained with {trained.n_agents} agents"
    if target.obs_dim != trained.obs_dim:
        raise ConfigError(f"env: each agent's observation has {target.obs_dim} values here and "
                          f"{trained.obs_dim} in training ({where}); the agent network takes {trained.obs_dim}")
    if target.action_names != trained.action_names:
        raise ConfigError(f"env: the actions differ from training ({', '.join(target.action_names)} vs "
                          f"{', '.join(trained.action_names)})")
    if learner_class(cfg.algo).ties_agent_count(cfg) and target.n_agents != trained.n_agents:
        why = "model.agent_id" if cfg.model.agent_id else f"{cfg.algo}'s agent-id input"
        raise ConfigError(f"env: the run's networks take a one-hot agent id of {trained.n_agents} agents "
                          f"({why}), so they cannot act for {target.n_agents}")
