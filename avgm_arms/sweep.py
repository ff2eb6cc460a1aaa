"""``avgm-arms sweep``: train several algorithms x seeds of one config as Ray tasks, then tabulate and plot.

    avgm-arms sweep configs/colift_2arms.yaml --algos avgm qmix vdn --seeds 0 1 2 --out results/c2 [key=value ...]
    avgm-arms sweep colift_2arms --grid env.penalty=0,0.3,1 --zip env.n_arms=2,4 env.min_lifters=2,3 --out OUT

The cells: the cartesian product of the ``--grid`` keys (``KEY=V1,V2,...``, any key the config takes)
and of the ``--zip`` groups (keys paired value by value, all of one length); one run per cell x
algorithm x seed. Every run is one Ray task (one CPU, one torch thread) that calls
:func:`avgm_arms.train.train` in the worker process, writing ``OUT/runs/ALGO__SEED/`` without a grid
and ``OUT/runs/CELL/ALGO__SEED/`` with one, ``CELL`` the cell's resolved values in the order given
(``env.penalty=0.3,env.n_arms=4``; a character outside ``A-Za-z0-9._+-`` as ``%XX``), its output and
any traceback in ``ALGO__SEED.log`` beside it. In-process rather than a subprocess of the CLI: a Ray worker is already a
process of its own (a crash there is a Ray ``WorkerCrashedError`` for that task only, tasks are never
retried), it imports torch once for many runs, and stopping the sweep (Ctrl-C, ``ray.cancel``) stops
the training itself instead of leaving orphaned children.

By default the command starts a local Ray with ``--jobs`` CPUs (default: every core) and shuts it down
at the end; ``--address`` connects to a running cluster instead (then ``OUT`` and the config must be
on a filesystem every node sees, and avgm-arms installed on every node), with ``--jobs`` capping the
runs in flight. A run directory is resumed or skipped only when its resolved config is the sweep's
cell (``env_steps`` may grow): then a run whose ``summary.json`` reaches the budget is skipped, and
one without (interrupted, or finished with a smaller ``env_steps``) is resumed from its checkpoint.
Any other run directory is refused, untouched, in one line: a different config (the keys that differ
are named), or a finished run whose checkpoint is gone. A run another process is writing (its
``.lock`` is held) is "running elsewhere". A failed run is reported with its one-line error and the
others go on. Then :mod:`avgm_arms.compare` writes ``OUT/table.md`` (final greedy success rate,
lone-lift rate and return per agent: interquartile mean with its 95% bootstrap interval, and every
seed; one row per algorithm and cell, one column per grid key), ``OUT/curves.png`` (mean and 95%
bootstrap band over seeds; one figure row per cell), with a grid ``OUT/final.png`` (final success
rate, a panel per cell), with two grid axes ``OUT/heatmap.png`` (final success IQM over them, a map
per algorithm) and ``OUT/runs.csv`` (the tidy table) from the sweep's own runs (refused runs and runs elsewhere left out); the sweep adds
``OUT/summaries.json``. Exit status 1 when a run failed or was refused.
"""

from __future__ import annotations

import json
import os
import shlex
import sys
import time
import traceback
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np

from avgm_arms.config import ConfigError, config_path

ALL_ALGOS = ("avgm", "qmix", "vdn", "iql", "ow_qmix", "cw_qmix", "qplex", "qtran", "maven", "qpd", "shapley")


# -- the cells ----------------------------------------------------------------------------------------
def split_values(text: str) -> list[str]:
    """``0,0.3,1`` -> ``["0", "0.3", "1"]``; a comma inside brackets (a YAML list) does not split."""
    values, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += (ch in "[{") - (ch in "]}")
        if ch == "," and depth == 0:
            values.append(text[start:i])
            start = i + 1
    return [*values, text[start:]]


def parse_axis(text: str, option: str) -> tuple[str, list[str]]:
    """``KEY=V1,V2,...`` -> (KEY, [V1, V2, ...])."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or key.startswith("-"):
        raise ConfigError(f"{option}: expected KEY=V1,V2,..., got '{text}'")
    if key in ("algo", "seed"):
        raise ConfigError(f"{option} {key}: the algorithms and seeds are --algos and --seeds")
    parts = split_values(values)
    if any(not v.strip() for v in parts):
        raise ConfigError(f"{option} {key}: expected values separated by commas, got '{values}'")
    return key, parts


def grid_cells(grid: list[str], zips: list[list[str]], overrides: list[str] = ()) -> list[tuple[str, ...]]:
    """Every cell's overrides (``KEY=VALUE``, grid keys first, then each zip group's), the cartesian
    product of the ``--grid`` axes and the ``--zip`` groups; ``[()]`` without either. Bad input is a
    ConfigError naming the option and key."""
    axes: list[list[tuple[str, ...]]] = []
    seen: set[str] = set()
    given = {o.partition("=")[0].strip() for o in overrides}

    def claim(key: str, option: str) -> None:
        if key in seen:
            raise ConfigError(f"{option} {key}: the key is given twice in --grid / --zip")
        if key in given:
            raise ConfigError(f"{option} {key}: the key is also an override ({key}=...); drop one")
        seen.add(key)

    for text in grid:
        key, values = parse_axis(text, "--grid")
        claim(key, "--grid")
        axes.append([(f"{key}={v}",) for v in values])
    for group in zips:
        pairs = [parse_axis(text, "--zip") for text in group]
        for key, _ in pairs:
            claim(key, "--zip")
        lengths = {len(v) for _, v in pairs}
        if len(lengths) > 1:
            counts = ", ".join(f"{k} has {len(v)}" for k, v in pairs)
            raise ConfigError(f"--zip: the keys of one --zip pair up value by value, but {counts} values "
                              "(an override after --zip is read as one of its keys: put it before)")
        axes.append([tuple(f"{k}={v[i]}" for k, v in pairs) for i in range(lengths.pop())])
    return [sum(combo, ()) for combo in product(*axes)]


def grid_keys(cell: tuple[str, ...]) -> list[str]:
    return [o.partition("=")[0] for o in cell]


def _cell_value(value: Any) -> str:
    """A resolved value as a folder name's text: 1.0 -> '1', 0.3 -> '0.3', True -> 'true'."""
    if isinstance(value, bool) or value is None:
        text = {True: "true", False: "false", None: "null"}[value]
    elif isinstance(value, float):
        text = repr(value)[:-2] if value.is_integer() and repr(value).endswith(".0") else repr(value)
    elif isinstance(value, (list, tuple)):
        text = ",".join(map(_cell_value, value))
    else:
        text = str(value)
    return "".join(c if c.isascii() and (c.isalnum() or c in "._+-") else f"%{ord(c):02X}" for c in text)


def cell_name(cell: tuple[str, ...], cfg) -> str:
    """The folder of a cell: ``key=value,...`` with each key's resolved value (``env.penalty=1`` and
    ``env.penalty=1.0`` are one cell); "" without a grid."""
    from avgm_arms.run import _flat

    flat = _flat(cfg.model_dump())
    parts = []
    for text in cell:
        key, _, raw = text.partition("=")
        parts.append(f"{key}={_cell_value(flat.get(key, raw))}")
    name = ",".join(parts)
    if len(name.encode()) > 200:
        raise ConfigError(f"--grid: the cell folder '{name[:60]}...' is too long a name; sweep fewer keys at once")
    return name


# -- the plan ---------------------------------------------------------------------------------------
@dataclass
class Job:
    algo: str
    seed: int
    run_dir: Path
    env_steps: int  # the budget the sweep asks for
    state: str  # "done" (skipped), "resume" (the directory holds this cell's run), "new", "refused" or "elsewhere"
    why: str = ""  # refused / elsewhere: the one-line reason
    cell: tuple[str, ...] = ()  # the cell's overrides (KEY=VALUE per grid key); () without a grid
    keys: dict[str, str] = field(default_factory=dict)  # grid key -> its value as the table shows it

    @property
    def name(self) -> str:
        """``ALGO__SEED``, or ``CELL/ALGO__SEED`` in a grid: the run's folder under ``OUT/runs``."""
        return f"{self.run_dir.parent.name}/{self.run_dir.name}" if self.cell else self.run_dir.name

    @property
    def overrides(self) -> list[str]:
        """What this run adds to the sweep's overrides."""
        return [*self.cell, f"algo={self.algo}", f"seed={self.seed}"]

    @property
    def log(self) -> Path:
        return self.run_dir.with_name(self.run_dir.name + ".log")


def read_summary(run_dir: Path) -> dict[str, Any] | None:
    path = run_dir / "summary.json"
    if not path.is_file():
        return None
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None  # a damaged summary: resume the run, which writes it again
    fields = {"algo": str, "seed": int, "env_steps": int, "success_rate": float, "return_per_agent": float}
    if not isinstance(summary, dict) or not all(isinstance(summary.get(k), t) for k, t in fields.items()):
        return None  # not a summary of ours: the same
    return summary


def run_state(cfg, run_dir: Path) -> tuple[str, str]:
    """What the sweep does with ``run_dir`` for the cell ``cfg`` (a resolved RunConfig): (state, why)."""
    from avgm_arms.run import RunDir, config_changes, resolve_config

    run = RunDir(run_dir)
    if not run.config_path.is_file():
        return "new", ""
    pid = run.held_elsewhere()
    if pid is not None:
        return "elsewhere", f"another avgm-arms process{f' (pid {pid})' if pid else ''} is writing {run_dir}"
    keep = "the run is kept as it is: rerun the sweep with its values or choose another --out"
    try:
        saved = resolve_config(run.saved_config())
    except ConfigError as exc:
        return "refused", f"its config.yaml is not a run config of this version ({exc}); {keep}"
    changes = config_changes(saved, cfg)
    if changes:
        return "refused", f"its config.yaml differs from this sweep's cell in {', '.join(changes)}; {keep}"
    summary = read_summary(run_dir)
    if summary is not None and summary["env_steps"] >= cfg.env_steps:
        return "done", ""
    if summary is not None and not run.checkpoint.exists():
        return "refused", (f"finished at {summary['env_steps']} env steps, but its checkpoint.pt is gone, so it "
                           f"cannot go on to {cfg.env_steps}; the run is kept as it is: choose another --out")
    return "resume", ""


def plan(config: str, algos: list[str], seeds: list[int], overrides: list[str], out: Path,
         grid: list[str] = (), zips: list[list[str]] = ()) -> list[Job]:
    """One job per (seed, cell, algo), seeds outermost (a sweep stopped early holds every cell and
    algorithm for seed 0). Every run's config is validated here, so a bad key or value is one line
    before anything starts; so are two values that resolve to one cell."""
    from avgm_arms.compare import key_texts
    from avgm_arms.run import load_config

    cells = grid_cells(list(grid), [list(z) for z in zips], overrides)
    jobs, names = [], {}
    for seed in seeds:
        for cell in cells:
            for algo in algos:
                job = Job(algo, seed, out, 0, "new", cell=cell)
                try:
                    cfg = load_config(config, [*overrides, *job.overrides])
                except ConfigError as exc:
                    raise (ConfigError(f"--grid cell {','.join(cell)}: {exc}") if cell else exc) from None
                name = cell_name(cell, cfg)
                if names.setdefault(name, cell) != cell:
                    raise ConfigError(f"--grid: {','.join(names[name])} and {','.join(cell)} are one cell "
                                      f"({name}); give each value once")
                job.run_dir = out / "runs" / name / f"{algo}__{seed}" if cell else out / "runs" / f"{algo}__{seed}"
                job.env_steps = cfg.env_steps
                job.state, job.why = run_state(cfg, job.run_dir)
                flat = key_texts(cfg.model_dump())
                job.keys = {k: flat.get(k, "") for k in grid_keys(cell)}
                jobs.append(job)
    return jobs


# -- one run (the Ray task's body) ------------------------------------------------------------------
def run_one(config: str, overrides: list[str], run_dir: str, resume: bool) -> dict[str, Any]:
    """Train one run in this process; never raises for a failed run: ``{"ok": False, "error": line}``
    (the traceback, if any, goes to the run's log). Whether it resumes is decided again here from the
    folder (``resume`` is the plan's decision): a run refused or running elsewhere by now is reported
    as such (``"refused"`` / ``"elsewhere"``: True), untouched."""
    import torch

    from avgm_arms.config import RunError
    from avgm_arms.envs.base import PhysicsError
    from avgm_arms.run import RunBusy, load_config
    from avgm_arms.train import train

    torch.set_num_threads(1)
    # one core per Ray task (no env workers, physics on the calling thread); a later override wins
    overrides = ["train.physics_threads=1", "train.env_workers=0", *overrides]
    run_path = Path(run_dir)
    try:  # the plan again: another sweep may have written the folder since
        state, why = run_state(load_config(config, overrides), run_path)
    except ConfigError as exc:
        state, why = "refused", str(exc)
    if state in ("refused", "elsewhere"):
        return {"ok": False, state: True, "error": why, "seconds": 0.0}
    if state == "done":
        return {"ok": True, "seconds": 0.0, "summary": read_summary(run_path)}
    resume = state == "resume"
    run_path.parent.mkdir(parents=True, exist_ok=True)
    log = run_path.with_name(run_path.name + ".log")
    start = time.time()
    with log.open("a") as f, redirect_stdout(f), redirect_stderr(f):
        print(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} pid {os.getpid()} "
              f"{'resume' if resume else 'train'} {run_dir}: {shlex.join([config, *overrides])}", flush=True)
        try:
            if resume:
                train(config, overrides, resume=run_path)
            else:
                train(config, overrides, out=run_path)
        except RunBusy as exc:  # another sweep took the folder between the check and the lock
            print(exc, flush=True)
            return {"ok": False, "elsewhere": True, "error": str(exc), "seconds": time.time() - start}
        except (ConfigError, RunError, PhysicsError) as exc:
            error = f"{type(exc).__name__}: {exc}"
            print(error, flush=True)
        except Exception as exc:  # a bug: keep the traceback in the log, report one line
            traceback.print_exc()
            error = f"{type(exc).__name__}: {exc}".splitlines()[0]
        else:
            error = None
    result = {"ok": error is None, "seconds": time.time() - start}
    if error is None:
        result["summary"] = read_summary(run_path)
    else:
        result["error"] = error
    return result


def _ray_error_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return f"{type(exc).__name__}: {lines[-1] if lines else ''}"


# -- the sweep --------------------------------------------------------------------------------------
def _check_reachable(address: str, timeout: float = 60.0) -> None:
    """``HOST:PORT`` (or ``ray://HOST:PORT``) must accept a connection and speak gRPC (Ray's GCS and
    its client server do) within ``timeout`` s: at any other port ray.init waits minutes."""
    import socket

    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto" and other forms: left to Ray
    try:
        socket.create_connection((host, int(port)), timeout=min(5.0, timeout)).close()
    except OSError as exc:
        raise ConfigError(f"--address {address}: no Ray cluster answers there ({exc.strerror or exc})") from None
    try:
        import grpc
    except ImportError:
        return  # no Ray either: _start_ray says so
    if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
        return  # a TLS cluster: a plain channel cannot tell; ray.init's own wait is bounded too
    with grpc.insecure_channel(f"{host}:{port}") as channel:
        try:
            grpc.channel_ready_future(channel).result(timeout=timeout)
        except grpc.FutureTimeoutError:
            raise ConfigError(f"--address {address}: no Ray cluster answered within {timeout:g} s "
                              "(--connect-timeout); something else listens on that port") from None


def _start_ray(address: str | None, jobs: int | None, connect_timeout: float = 60.0) -> None:
    """Connect to ``address`` (waiting at most ``connect_timeout`` seconds) or start a local Ray with
    ``jobs`` CPUs (default: every core)."""
    import logging

    try:
        import ray
    except ImportError:
        raise ConfigError("sweep needs Ray: pip install 'avgm-arms[ray]' (or '.[ray]' in a checkout)") from None
    import signal

    quiet = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
    sigterm = signal.getsignal(signal.SIGTERM)  # ray.init installs its own; SIGTERM stays what the CLI made it
    if address is not None:
        _connect(ray, address, connect_timeout, quiet)
    else:
        ray.init(address="local", num_cpus=jobs or os.cpu_count() or 1, **quiet)
    if sigterm is not None:
        signal.signal(signal.SIGTERM, sigterm)


def _connect(ray, address: str, timeout: float, quiet: dict) -> None:
    """ray.init(address) in a thread, waited for at most ``timeout`` s: at a port that accepts
    connections but is no Ray cluster, Ray's client retries for minutes."""
    import logging
    import threading

    outcome: dict[str, BaseException | None] = {}

    def connect() -> None:
        try:
            ray.init(address=address, **quiet)
            outcome["error"] = None
        except BaseException as exc:  # noqa: BLE001 - handed to the caller below
            outcome["error"] = exc

    # ray.init off the main thread warns that it cannot set its SIGTERM handler: the CLI keeps its own
    not_main = logging.Filter()
    not_main.filter = lambda record: "not the main thread" not in record.getMessage()
    worker_log = logging.getLogger("ray._private.worker")
    worker_log.addFilter(not_main)
    thread = threading.Thread(target=connect, name="ray.init", daemon=True)
    try:
        thread.start()
        thread.join(timeout)
    finally:
        worker_log.removeFilter(not_main)
    if thread.is_alive():  # left waiting in its daemon thread; this process ends with the error
        raise ConfigError(f"--address {address}: no Ray cluster answered within {timeout:g} s "
                          "(--connect-timeout); is a Ray head running there?")
    exc = outcome["error"]
    if isinstance(exc, (ConnectionError, ValueError, RuntimeError)):
        raise ConfigError(f"--address {address}: cannot connect to a Ray cluster ({str(exc).splitlines()[0]})") \
            from None
    if exc is not None:
        raise exc


def not_run(jobs: list[Job]) -> dict[str, dict]:
    """The results of the jobs the plan did not start: refused, or running elsewhere."""
    return {j.name: {"ok": False, j.state: True, "error": j.why, "seconds": 0.0}
            for j in jobs if j.state in ("refused", "elsewhere")}


def run_sweep(jobs: list[Job], config: str, overrides: list[str], limit: int | None,
              address: str | None, connect_timeout: float = 60.0,
              out: Path | None = None) -> tuple[dict[str, dict], str]:
    """Run the jobs that are not done as Ray tasks; returns {job name: result} and where they ran.
    With ``out``, OUT/runs.csv is rewritten as each run finishes (:func:`save_tidy`)."""
    from tqdm import tqdm

    todo = [j for j in jobs if j.state in ("new", "resume")]
    results: dict[str, dict] = not_run(jobs)
    bar = tqdm(total=len(jobs), unit="run", desc="sweep", file=sys.stderr, dynamic_ncols=True)

    def report(line: str) -> None:
        bar.write(f"{time.strftime('%H:%M:%S')} {line}", file=sys.stdout)
        sys.stdout.flush()

    for j in jobs:
        if j.state == "done":
            report(f"skip {j.name}: finished ({j.env_steps} env steps, {j.run_dir / 'summary.json'})")
        elif j.state in ("refused", "elsewhere"):
            report(f"{'REFUSED' if j.state == 'refused' else 'running elsewhere'} {j.name}: {j.why}")
        else:
            continue
        bar.update()
    where = "nothing left to run"
    if not todo:
        bar.close()
        return results, where
    _start_ray(address, limit, connect_timeout)
    import ray

    try:
        cpus = int(ray.cluster_resources().get("CPU", 0))
        where = f"Ray cluster {address}, {cpus} CPUs" if address else f"local Ray, {cpus} CPUs"
        bar.write(f"{len(todo)} runs on {where}" + (f", at most {limit} at a time" if limit else ""),
                  file=sys.stdout)
        task = ray.remote(num_cpus=1, max_retries=0)(run_one)
        waiting = list(todo)
        in_flight: dict[Any, Job] = {}
        while waiting or in_flight:
            # Ray's pattern for capping the tasks in flight (ray.wait); locally num_cpus caps them too
            while waiting and (limit is None or len(in_flight) < limit):
                j = waiting.pop(0)
                args = [*overrides, *j.overrides, "train.progress=false"]
                in_flight[task.remote(config, args, str(j.run_dir), j.state == "resume")] = j
            # with a timeout: a blocking ray.wait would hold Ctrl-C / SIGTERM until a run ends
            ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=0.5)
            for ref in ready:
                j = in_flight.pop(ref)
                try:
                    res = ray.get(ref)
                except ray.exceptions.RayError as exc:  # the worker died (a crash, memory): this run only
                    res = {"ok": False, "error": _ray_error_line(exc), "seconds": float("nan")}
                results[j.name] = res
                if res.get("refused") or res.get("elsewhere"):
                    report(f"{'REFUSED' if res.get('refused') else 'running elsewhere'} {j.name}: {res['error']}")
                elif res["ok"]:
                    s = res["summary"] or {}
                    report(f"done {j.name} ({res['seconds']:.0f} s): success {s.get('success_rate', float('nan')):.2f}, "
                           f"return/agent {s.get('return_per_agent', float('nan')):.3f}")
                    if out is not None:
                        save_tidy(jobs, out)
                else:
                    report(f"FAILED {j.name}: {res['error']} (log: {j.log})")
                bar.update()
    except KeyboardInterrupt:
        for ref in list(in_flight):
            ray.cancel(ref, force=True)
        raise
    finally:
        bar.close()
        ray.shutdown()
    return results, where


# -- table and curves: avgm_arms.compare --------------------------------------------------------
def runs_from(dirs: list[Path], out: Path) -> list:
    """The runs of these folders named from OUT, as `compare OUT` names them, so that the sweep and a
    compare rebuilding OUT/runs.csv name each run alike (and so keep one row per run)."""
    from avgm_arms.compare import load_run_dir

    return [r for r in (load_run_dir(d, out) for d in dirs) if r is not None]


def save_tidy(jobs: list[Job], out: Path) -> None:
    """OUT/runs.csv, the tidy table, of the runs finished so far: a sweep stopped early keeps its table
    (the run folders are not in git; the table is what gets committed)."""
    from avgm_arms.compare import write_tidy

    done = [j.run_dir for j in jobs if j.state not in ("refused", "elsewhere") and read_summary(j.run_dir)]
    runs = runs_from(done, out)
    if runs:
        write_tidy(out / "runs.csv", runs)


SWEEP_METRICS = "eval_success_rate,eval_lone_lift_rate,eval_return_per_agent"


def unfinished(entry: dict) -> str:
    """"" for a run's summary; else what became of it: "refused", "running elsewhere" or "failed"."""
    if entry.get("elsewhere"):
        return "running elsewhere"
    if entry.get("failed"):
        return "refused" if entry.get("refused") else "failed"
    return ""


def tabulate(jobs: list[Job], out: Path, title: str, summaries: list[dict]) -> tuple[str, str, bool]:
    """The compare module's final-value table of the sweep's own runs, one row per algorithm and cell
    (``--by algo,KEY,...``: a column per grid key), its curves (OUT/curves.png: one figure row per
    cell), with a grid the final success rates (OUT/final.png: a panel per cell), and the tidy table
    (OUT/runs.csv). Refused runs and runs another process is writing are left out (their folders hold
    another config's or an unfinished run's numbers); an algorithm and cell without a run reads what
    became of its runs. Returns (table, code line, whether OUT/heatmap.png was drawn)."""
    from avgm_arms.compare import (commit_note, final_table, group, plot_curves, plot_final, plot_heatmap,
                                   write_tidy)

    state = {s["run"]: unfinished(s) for s in summaries}
    dirs = [j.run_dir for j in jobs if (j.run_dir / "metrics.csv").is_file()
            and state.get(j.name) not in ("refused", "running elsewhere")]
    runs = runs_from(dirs, out)
    metrics = SWEEP_METRICS.split(",")
    keys = list(jobs[0].keys) if jobs else []
    by = ["algo", *keys]
    groups = group(runs, by)
    heat = False
    text = final_table(groups, by, metrics) if runs else "| " + " | ".join([*by, "runs"]) + " |\n" + "|---" * (len(by) + 1) + "|\n"
    missing: dict[tuple[str, ...], list[str]] = {}
    for j in jobs:
        row = (j.algo, *j.keys.values())
        if " / ".join(row) not in groups:
            missing.setdefault(row, []).append(state.get(j.name, ""))
    for row, what in missing.items():
        text += f"| {' | '.join(row)} | {', '.join(dict.fromkeys(w for w in what if w)) or 'failed'} |\n"
    if runs:
        text += "\nCost of each run (summary.json):\n\n" + cost_table(groups, " / ".join(by))
        plot_curves(group(runs, ["algo"]), metrics, out / "curves.png", rows=keys or None, title=title)
        if keys:
            plot_final(group(runs, ["algo"]), metrics[0], out / "final.png", rows=keys, title=title)
        axes = heatmap_axes([j.keys for j in jobs], keys)
        if axes:
            plot_heatmap(group(runs, ["algo"]), metrics[0], out / "heatmap.png", *axes, title=title)
            heat = True
        write_tidy(out / "runs.csv", runs)
    return text, (commit_note(runs) if runs else "Code: no finished run.\n"), heat


def heatmap_axes(cells: list[dict[str, str]], keys: list[str]) -> tuple[str, str] | None:
    """The heat map's (x, y) for the planned cells (key -> value each): the first key with more than one
    value and the first later one not paired with it value by value (a --zip partner); None without."""
    varying = [k for k in keys if len({c[k] for c in cells}) > 1]
    for i, x in enumerate(varying):
        for y in varying[i + 1:]:
            pairs = {(c[x], c[y]) for c in cells}
            if len(pairs) > max(len({p[0] for p in pairs}), len({p[1] for p in pairs})):
                return x, y
    return None


COST_COLUMNS = (("wall_seconds", "wall s", 0), ("env_step_seconds", "env-step s", 0),
                ("update_seconds", "update s", 0), ("updates_per_second", "updates per s", 1))


def cost_table(groups: dict[str, list], label: str = "algo") -> str:
    """Per algorithm, the mean over its runs of each run's cost (summary.json); blank, not zero, where a
    run's summary was written before summaries carried the figure."""
    lines = [f"| {label} | " + " | ".join(f"{col} per run (mean)" for _, col, _ in COST_COLUMNS) + " |",
             "|---|" + "---|" * len(COST_COLUMNS)]
    for name, runs in groups.items():
        cells = []
        for key, _, digits in COST_COLUMNS:
            vals = [r.final.get(key) for r in runs]
            cells.append(f"{np.mean(vals):.{digits}f}" if vals and all(v is not None for v in vals) else "")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# -- the command ------------------------------------------------------------------------------------
def sweep(config: str, algos: list[str], seeds: list[int], overrides: list[str], out: str | Path,
          jobs: int | None = None, address: str | None = None, plot_only: bool = False,
          command: str | None = None, connect_timeout: float = 60.0, grid: list[str] = (),
          zips: list[list[str]] = ()) -> int:
    out = Path(out).absolute()
    config = str(config_path(config).absolute())  # a file or a preset name; the Ray workers get the path
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: '{out}' is not a directory")
    if address is not None and not plot_only:
        _check_reachable(address, connect_timeout)
    plan_jobs = plan(config, algos, seeds, overrides, out, grid, zips)
    if plot_only and not any(j.state not in ("refused", "elsewhere") and read_summary(j.run_dir) is not None
                             for j in plan_jobs):
        raise ConfigError(f"--plot-only: {out} holds no finished run of {', '.join(algos)} x seeds "
                          f"{', '.join(map(str, seeds))} with this config; nothing to plot")
    out.mkdir(parents=True, exist_ok=True)
    start = time.time()
    if plot_only:
        results, where = not_run(plan_jobs), None
    else:
        results, where = run_sweep(plan_jobs, config, overrides, jobs, address, connect_timeout, out)
    summaries = []
    for j in plan_jobs:
        res = results.get(j.name)
        summary = read_summary(j.run_dir)
        head = {"run": j.name, "algo": j.algo, "seed": j.seed, **({"cell": j.keys} if j.cell else {})}
        if res is not None and res.get("elsewhere"):
            summaries.append({**head, "elsewhere": True, "error": res["error"]})
        elif res is not None and not res["ok"]:
            summaries.append({**head, "failed": True, "error": res["error"],
                              **({"refused": True} if res.get("refused") else {})})
        elif summary is not None:
            summaries.append({**head, **summary})
        elif not plot_only:
            summaries.append({**head, "failed": True, "error": "no summary.json"})
    failed = [s for s in summaries if s.get("failed")]
    stem = Path(config).stem
    if plot_only:
        how = "table and plot rebuilt from the run directories"
    else:
        how = f"{where}; sweep wall time {time.time() - start:.0f} s"
    table, code, heat = tabulate(plan_jobs, out, stem, summaries)
    cells = len({j.cell for j in plan_jobs})
    axes = "".join(f" x {k}" for k in (plan_jobs[0].keys if plan_jobs else {}))
    text = (f"# {stem}: {', '.join(algos)} x seeds {seeds}{axes}" + (f" ({cells} cells)" if axes else "") + "\n\n"
            f"Command: `{command or 'avgm-arms sweep'}` ({time.strftime('%Y-%m-%d')}, {how})\n\n"
            + code + "\nFinal greedy evaluation of each run (summary.json; IQM and 95% bootstrap interval "
            "over seeds, `avgm-arms compare`).\n\n" + table)
    for kind, heading in (("failed", "Failed runs"), ("refused", "Refused runs (kept as they are, not tabulated)")):
        these = [s for s in failed if unfinished(s) == kind]
        if these:
            text += f"\n{heading}:\n\n" + "".join(f"- {s['run']}: {s['error']}\n" for s in these)
    elsewhere = [s for s in summaries if s.get("elsewhere")]
    if elsewhere:
        text += "\nRunning elsewhere (not tabulated; rerun the sweep or --plot-only when they end):\n\n" + "".join(
            f"- {s['run']}: {s['error']}\n" for s in elsewhere)
    (out / "table.md").write_text(text)
    (out / "summaries.json").write_text(json.dumps(summaries, indent=1))
    print(text, end="")
    print(f"table: {out / 'table.md'}\ncurves: {out / 'curves.png'}\n"
          + (f"final values: {out / 'final.png'}\n" if axes else "")
          + (f"heat map: {out / 'heatmap.png'}\n" if heat else "")
          + f"tidy table: {out / 'runs.csv'}")
    return 1 if failed else 0
