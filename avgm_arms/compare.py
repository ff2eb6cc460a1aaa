"""``avgm-arms compare``: runs, sweeps or tidy tables in; curves, a final-value table and a tidy table out.

    avgm-arms compare RUN_OR_SWEEP_DIRS_OR_TIDY_CSV... [--by algo,env.penalty] [--metric ...]
        [--where KEY=V1,V2] [--each-seed] [--out DIR | --png F --table F --csv F]

The one reader of run folders' ``metrics.csv`` / ``summary.json`` / ``config.yaml``. A source is a run
directory (``config.yaml`` + ``metrics.csv``), a folder searched for them (a sweep, a study), or a tidy
table (``.csv``) that this module wrote. Runs are grouped by ``--by`` keys: any resolved config key in
dotted form (``algo``, ``env.penalty``, ``train.gamma``) or ``folder`` (the run's parent folder under its
source), ``run``, ``seed``, ``commit``.

* **Curves**: one panel per metric (``--rows KEY``: one figure row per value), one line per group: the
  mean over its runs and a 95% bootstrap band of that mean (``--each-seed``: one panel per seed instead).
* **Final-value table**: one row per group (a column per ``--by`` key, numbers in order of value); per
  metric the interquartile mean (IQM: the mean of the middle 50%
  of the runs' final values, as ``scipy.stats.trim_mean(x, 0.25)`` and rliable's ``aggregate_iqm``) with
  a 95% percentile-bootstrap interval over runs, and every run's value. A final value is the run's
  ``summary.json`` (its final greedy evaluation); a run without one (stopped) counts its last
  ``metrics.csv`` row and is marked. ``--last K``: a run's value is instead the mean of its last K logged
  values of the metric (its last K evaluations), steadier than one 16-episode evaluation for a learner that
  oscillates; the tidy table keeps the final values.
* **Final-value figure** (``--final-png``): per group a dot per run, the IQM and its interval, for the
  first ``--metric``; ``--rows`` gives each value its own panel.
* **Heat map** (``--heatmap X,Y``): per group a map of the first ``--metric``'s final IQM over two keys
  (e.g. ``env.penalty,env.n_arms``), each cell's value and run count written in it.
* **Tidy table**: one row per run and logged step (``phase`` ``train``) plus one row per run with its
  final values (``phase`` ``final``, or ``stopped``): the columns before ``phase`` are the run's keys
  (``run``, ``folder``, ``commit``, ``seed``, ``algo``, ``dirty``, ``env.task``, ``env_steps`` and every
  config key that varies among the runs or that sets an algorithm's option away from its default),
  the columns after ``env_steps`` its metrics.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import yaml

from avgm_arms.config import ConfigError

#: summary.json fields and the metrics.csv columns they are the final values of
SUMMARY_AS_METRIC = {"success_rate": "eval_success_rate", "return_per_agent": "eval_return_per_agent",
                     "lone_lift_rate": "eval_lone_lift_rate"}
DEFAULT_METRICS = ("eval_return_per_agent", "eval_success_rate")
NO_COMMIT = "none recorded"
ALWAYS_KEYS = ("run", "folder", "commit", "seed", "algo")  # first columns of every tidy table
META_KEYS = ("dirty", "env.task", "env_steps")  # then these, so that tables of several studies filter alike
CONFIDENCE = 0.95


# -- statistics -------------------------------------------------------------------------------------
def iqm(values: Sequence[float]) -> float:
    """Interquartile mean: sort, drop floor(n/4) values at each end, average the rest (n >= 1)."""
    x = np.sort(np.asarray(values, dtype=float).ravel())
    if x.size == 0:
        raise ValueError("iqm of no values")
    cut = int(0.25 * x.size)
    return float(x[cut:x.size - cut].mean())


def bootstrap_ci(values: Sequence[float], stat=iqm, reps: int = 2000, level: float = CONFIDENCE,
                 seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of ``stat`` over ``values`` resampled with replacement."""
    x = np.asarray(values, dtype=float).ravel()
    if x.size == 1:
        return float(x[0]), float(x[0])
    rng = np.random.default_rng(seed)
    samples = x[rng.integers(0, x.size, size=(reps, x.size))]
    if stat is iqm:  # the vectorised form of iqm over the resamples
        samples.sort(axis=1)
        cut = int(0.25 * x.size)
        stats = samples[:, cut:x.size - cut].mean(1)
    else:
        stats = np.array([stat(s) for s in samples])
    lo, hi = np.percentile(stats, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def mean_band(ys: np.ndarray, reps: int = 1000, level: float = CONFIDENCE, seed: int = 0):
    """ys (S runs, X points) -> mean (X,) and the 95% bootstrap band of the mean over runs (X,), (X,)."""
    mean = ys.mean(0)
    if ys.shape[0] == 1:
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    means = ys[rng.integers(0, ys.shape[0], size=(reps, ys.shape[0]))].mean(1)  # (reps, X)
    lo, hi = np.percentile(means, [50 * (1 - level), 50 * (1 + level)], axis=0)
    return mean, lo, hi


# -- runs -------------------------------------------------------------------------------------------
@dataclass
class Run:
    """One run: its keys (flattened resolved config, folder, commit), curves and final values."""

    keys: dict[str, Any]
    steps: np.ndarray
    curves: dict[str, np.ndarray]
    final: dict[str, float] = field(default_factory=dict)
    stopped: bool = False  # no summary.json: the final values are the last metrics row

    def key(self, name: str) -> str:
        return _text(self.keys.get(name, ""))


def _text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        elif isinstance(v, list):
            out[prefix + k] = ",".join(map(str, v))
        else:
            out[prefix + k] = v
    return out


def key_texts(config: dict) -> dict[str, str]:
    """A config (dict) as a run's keys read: dotted key -> the text the tables and ``--where`` use."""
    return {k: _text(v) for k, v in _flatten(config).items()}


def _float(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def load_run_dir(path: Path, source: Path) -> Run | None:
    """A run directory as a Run (None: an empty metrics.csv); ``source`` names its folder."""
    cfg = {}
    if (path / "config.yaml").is_file():
        cfg = yaml.safe_load((path / "config.yaml").read_text(encoding="utf-8")) or {}
    with (path / "metrics.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return None
    summary = None
    if (path / "summary.json").is_file():
        try:
            summary = json.loads((path / "summary.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            summary = None
    prov = (cfg.pop("provenance", None) or {}) if isinstance(cfg, dict) else {}
    if not prov.get("commit") and isinstance(summary, dict):
        prov = summary.get("provenance") or {}
    keys = _flatten(cfg)
    rel = path.relative_to(source) if path != source else Path(path.name)
    keys["run"] = rel.as_posix()
    keys["folder"] = rel.parent.as_posix() if path != source else (path.parent.name or ".")
    keys["commit"] = prov.get("commit") or NO_COMMIT
    keys["dirty"] = prov.get("dirty", "")
    keys.setdefault("algo", (summary or {}).get("algo", ""))
    keys.setdefault("seed", (summary or {}).get("seed", ""))
    columns = [c for c in rows[0] if c != "env_steps"]
    curves = {c: np.array([_float(r[c]) for r in rows]) for c in columns}
    curves = {c: v for c, v in curves.items() if not np.isnan(v).all()}
    steps = np.array([_float(r["env_steps"]) for r in rows])
    final = {c: float(v[-1]) for c, v in curves.items()}
    stopped = not isinstance(summary, dict)
    if not stopped:
        for k, v in summary.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in ("seed",):
                final[SUMMARY_AS_METRIC.get(k, k)] = float(v)
    final.setdefault("env_steps", float(steps[-1]))
    return Run(keys, steps, curves, final, stopped)


def find_run_dirs(path: Path) -> list[Path]:
    if (path / "metrics.csv").is_file():
        return [path]
    return sorted({m.parent for m in path.rglob("metrics.csv")})


def load_sources(sources: Iterable[str | Path]) -> list[Run]:
    """Run directories, folders of them and tidy tables; a path that is none of these is a ConfigError."""
    runs: list[Run] = []
    for src in map(Path, sources):
        if src.is_file() and src.suffix == ".csv":
            runs += read_tidy(src)
        elif src.is_dir():
            found = find_run_dirs(src)
            if not found:
                raise ConfigError(f"compare: '{src}' holds no run directory (config.yaml + metrics.csv) "
                                  "and is not a tidy table (.csv)")
            runs += [r for r in (load_run_dir(d, src) for d in found) if r is not None]
        else:
            raise ConfigError(f"compare: '{src}' is neither a run directory, a folder of runs nor a tidy "
                              "table (.csv)")
    return runs


# -- the tidy table ---------------------------------------------------------------------------------
def varying_keys(runs: list[Run]) -> list[str]:
    """Config keys whose value differs between the runs (beside the always-present ones)."""
    names = sorted({k for r in runs for k in r.keys} - set(ALWAYS_KEYS) - set(META_KEYS))
    return [k for k in names if len({r.key(k) for r in runs}) > 1]


def set_keys(runs: list[Run]) -> list[str]:
    """Options of a run's own algorithm section (``avgm.*``, ``wqmix.*`` ...) that it sets away from their
    defaults, so that a study of one such value (every run ``avgm.credit=none``) still names it."""
    from avgm_arms.learners import ALGOS, learner_class
    from avgm_arms.run import RunConfig

    found: dict[str, None] = {}
    for r in runs:
        section = learner_class(r.key("algo")).config_key if r.key("algo") in ALGOS else None
        if section is None:
            continue
        defaults = key_texts({section: RunConfig.model_fields[section].default.model_dump()})
        found.update((k, None) for k, v in defaults.items() if k in r.keys and r.key(k) != v)
    return list(found)


def same_run(a: Run, b: Run) -> bool:
    """Two rows of tidy tables are one run when they agree on its folder name, seed, algorithm and every
    ``env.*`` key both record (a rerun at another commit is the same run, newer; an older table may
    record fewer env keys, a blank is not recorded)."""
    env = [k for k in a.keys if k.startswith("env.") and a.key(k) and b.key(k)]
    return all(a.key(k) == b.key(k) for k in ("run", "folder", "seed", "algo", *env))


def env_keys(runs: list[Run]) -> list[str]:
    return sorted({k for r in runs for k in r.keys if k.startswith("env.")} - set(META_KEYS))


def write_tidy(path: Path, runs: list[Run], keep: bool = True) -> int:
    """Write the tidy table atomically; returns its number of rows. Every ``env.*`` key is a column even
    where it does not vary, so that a table names its task and tables of several studies combine by
    task. With ``keep``, the runs of the table already at ``path`` that ``runs`` lacks stay in it: raw
    run folders are not in git, and a table rebuilt where some are gone must not lose their runs."""
    if keep and path.is_file():
        kept = [old for old in read_tidy(path) if not any(same_run(old, r) for r in runs)]
        if kept:
            print(f"tidy table {path}: kept {len(kept)} runs whose run folders are not among the sources",
                  file=sys.stderr)
        runs = [*kept, *runs]
    env = env_keys(runs)
    extra = dict.fromkeys([*varying_keys(runs), *sorted(set_keys(runs))])
    keys = [*ALWAYS_KEYS, *META_KEYS, *env, *(k for k in extra if k not in env)]
    metrics = sorted({m for r in runs for m in (*r.curves, *r.final)} - {"env_steps"})
    rows = []
    for r in runs:
        head = [r.key(k) for k in keys]
        for i, step in enumerate(r.steps):
            rows.append([*head, "train", _num(step), *(_num(r.curves[m][i]) if m in r.curves else "" for m in metrics)])
        rows.append([*head, "stopped" if r.stopped else "final", _num(r.final.get("env_steps", r.steps[-1])),
                     *(_num(r.final[m]) if m in r.final else "" for m in metrics)])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow([*keys, "phase", "step", *metrics])
        w.writerows(rows)
    tmp.replace(path)
    return len(rows)


def _num(x: float) -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{float(x):.6g}"


def read_tidy(path: Path) -> list[Run]:
    """The runs of a tidy table (``write_tidy``'s format)."""
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        p = header.index("phase") if header and "phase" in header else -1
        # the logged step's column: "step" (tables before 2026-12-23 named it env_steps, as the budget)
        if p < 0 or header[p + 1: p + 2] not in (["step"], ["env_steps"]):
            raise ConfigError(f"compare: '{path}' is not a tidy table (no 'phase' column followed by 'step')")
        rows = list(reader)
    keys, metrics = header[:p], header[p + 2:]
    by_run: dict[tuple, list[list[str]]] = {}
    for row in rows:
        by_run.setdefault(tuple(row[:p]), []).append(row)
    runs = []
    for head, group in by_run.items():
        train = [r for r in group if r[p] == "train"]
        last = [r for r in group if r[p] in ("final", "stopped")]
        steps = np.array([_float(r[p + 1]) for r in train])
        curves = {m: np.array([_float(r[p + 2 + i]) for r in train]) for i, m in enumerate(metrics)}
        curves = {m: v for m, v in curves.items() if v.size and not np.isnan(v).all()}
        final = {}
        if last:
            final = {m: _float(last[0][p + 2 + i]) for i, m in enumerate(metrics) if last[0][p + 2 + i] != ""}
            final["env_steps"] = _float(last[0][p + 1])
        runs.append(Run(dict(zip(keys, head)), steps, curves, final, stopped=bool(last) and last[0][p] == "stopped"))
    return runs


def last_mean(runs: list[Run], metrics: Sequence[str], k: int) -> list[Run]:
    """The runs with each metric's final value replaced by the mean of its last ``k`` logged values
    (the rows where the metric was logged: an evaluation metric's last k evaluations)."""
    if k < 1:
        raise ConfigError(f"--last: expected a count of evaluations >= 1, got {k}")
    out = []
    for r in runs:
        final = dict(r.final)
        for m in metrics:
            v = r.curves.get(m)
            if v is not None and (v := v[~np.isnan(v)]).size:
                final[m] = float(v[-k:].mean())
        out.append(replace(r, final=final))
    return out


# -- grouping ---------------------------------------------------------------------------------------
def parse_keys(text: str | None, runs: list[Run], option: str) -> list[str]:
    names = [k.strip() for k in (text or "").split(",") if k.strip()]
    valid = sorted({k for r in runs for k in r.keys})
    bad = [k for k in names if k not in valid]
    if bad:
        raise ConfigError(f"{option}: '{bad[0]}' is not a key of these runs; valid: {', '.join(valid)}")
    return names


def select(runs: list[Run], where: list[str]) -> list[Run]:
    """``KEY=V1,V2`` conditions, all of which a run must meet (one of the values each)."""
    for cond in where:
        key, sep, values = cond.partition("=")
        if not sep or not key:
            raise ConfigError(f"--where: expected KEY=VALUE[,VALUE...], got '{cond}'")
        parse_keys(key, runs, "--where")
        wanted = set(values.split(","))
        runs = [r for r in runs if r.key(key) in wanted]
    if not runs:
        raise ConfigError(f"--where {' '.join(where)}: no run left")
    return runs


def group(runs: list[Run], by: list[str]) -> dict[str, list[Run]]:
    """Runs by their values of ``by``, labelled "v1 / v2"; a run without a key (a tidy table that did not
    record it: the value its whole study shared) shows it as "(blank)"."""
    groups: dict[str, list[Run]] = {}
    for r in sorted(runs, key=lambda r: ([_value_order(r.key(k)) for k in by], _seed_order(r))):
        label = " / ".join(r.key(k) or "(blank)" for k in by) if by else "all runs"
        groups.setdefault(label, []).append(r)
    return groups


def _value_order(text: str):
    """Numbers by value (2 before 10), then text."""
    number = _float(text)
    return (0, number, "") if not math.isnan(number) else (1, 0.0, text)


def _seed_order(r: Run):
    s = r.key("seed")
    return (0, int(s), "") if s.lstrip("-").isdigit() else (1, 0, s)


def check_metrics(metrics: list[str], runs: list[Run]) -> None:
    valid = sorted({m for r in runs for m in (*r.curves, *r.final)} - {"env_steps"})
    for m in metrics:
        if m not in valid:
            raise ConfigError(f"--metric: '{m}' is not a metric of these runs; valid: {', '.join(valid)}")


def aligned(runs: list[Run], metric: str):
    """Common x (the union of steps up to the shortest run) and every run's curve on it (S, X)."""
    runs = [r for r in runs if metric in r.curves and r.steps.size]
    if not runs:
        return None, None
    end = min(r.steps.max() for r in runs)
    x = np.unique(np.concatenate([r.steps[r.steps <= end] for r in runs]))
    ys = np.stack([np.interp(x, r.steps, r.curves[metric]) for r in runs])
    return x, ys


# -- outputs ----------------------------------------------------------------------------------------
def final_table(groups: dict[str, list[Run]], by: list[str], metrics: list[str], reps: int = 2000,
                last: int | None = None) -> str:
    """Markdown: per group its keys (a column each), runs, and per metric the IQM [95% CI] and every
    run's value (``last``: the values are means of the last evaluations, and the headers say so)."""
    head = [*by, "runs"] if by else ["group", "runs"]
    for m in metrics:
        name = m if last is None else f"{m} (mean of last {last})"
        head += [f"{name} IQM [95% CI]", f"{name} per run"]
    head += ["wall s (mean)", "commit"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, runs in groups.items():
        cells = [*(runs[0].key(k) for k in by), str(len(runs))] if by else [name, str(len(runs))]
        for m in metrics:
            vals = [(r.final.get(m, math.nan), r) for r in runs]
            ok = [v for v, _ in vals if not math.isnan(v)]
            if ok:
                lo, hi = bootstrap_ci(ok, reps=reps)
                cells.append(f"{iqm(ok):.3f} [{lo:.3f}, {hi:.3f}]")
            else:
                cells.append("")
            cells.append(", ".join(_per_run(v, r) for v, r in vals))
        walls = [r.final["wall_seconds"] for r in runs if "wall_seconds" in r.final]
        cells.append(f"{np.mean(walls):.0f}" if walls else "")
        commits = sorted({r.key("commit")[:10] if r.key("commit") != NO_COMMIT else NO_COMMIT for r in runs})
        cells.append(", ".join(commits))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _per_run(value: float, run: Run) -> str:
    text = "n/a" if math.isnan(value) else f"{value:.3f}"
    if run.stopped:
        text += f" (stopped at {run.final.get('env_steps', run.steps[-1]) / 1000:.0f}k)"
    return text


def facet(run: Run, keys: list[str]) -> str:
    """The panel a run goes in: ``env.penalty=0.3, env.n_arms=4``."""
    return ", ".join(f"{k}={run.key(k)}" for k in keys)


def facets(groups: dict[str, list[Run]], keys: list[str]) -> list[str]:
    """Every panel of these runs, numbers in order of value."""
    runs = sorted((r for rs in groups.values() for r in rs), key=lambda r: [_value_order(r.key(k)) for k in keys])
    return list(dict.fromkeys(facet(r, keys) for r in runs))


def shared_axes(rows: list[str] | None) -> bool:
    """Whether a figure's panels share their axes: not when they are different tasks (``env.task`` a
    ``rows`` key), whose budgets and returns differ by orders of magnitude (co-lift 16k steps and returns
    near 1, the grid 330k and returns near 70)."""
    return not rows or "env.task" not in rows


def plot_curves(groups: dict[str, list[Run]], metrics: list[str], path: Path, *, each_seed: bool = False,
                rows: list[str] | None = None, target: float | None = None, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(groups)
    colours = {n: plt.cm.tab10(i % 10) for i, n in enumerate(names)}
    if each_seed:  # one row per metric, one column per seed
        seeds = sorted({r.key("seed") for rs in groups.values() for r in rs}, key=lambda s: (len(s), s))
        panels = [(m, s) for m in metrics for s in seeds]
        n_rows, n_cols = len(metrics), len(seeds)
    else:  # one row per value of the --rows keys, one column per metric
        values = facets(groups, rows) if rows else [""]
        panels = [(m, v) for v in values for m in metrics]
        n_rows, n_cols = len(values), len(metrics)
    ncol = min(len(names), 3) or 1
    legend_in = 0.3 + 0.22 * (1 + (len(names) - 1) // ncol)  # inches under the panels for the legend
    height = 3.1 * n_rows + legend_in
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(4.4 * n_cols, height), squeeze=False,
                             sharex=shared_axes(rows))
    for ax, (metric, part) in zip(axes.ravel(), panels):
        for name, runs in groups.items():
            if each_seed:
                runs = [r for r in runs if r.key("seed") == part]
            elif rows:
                runs = [r for r in runs if facet(r, rows) == part]
            x, ys = aligned(runs, metric)
            if x is None:
                continue
            if each_seed:
                ax.plot(x / 1000, ys[0], lw=1.2, color=colours[name], label=name)
                continue
            mean, lo, hi = mean_band(ys)
            ax.plot(x / 1000, mean, lw=1.3, color=colours[name], label=f"{name} ({len(ys)})")
            ax.fill_between(x / 1000, lo, hi, color=colours[name], alpha=0.2, linewidth=0)
        if target is not None:
            ax.axhline(target, ls="--", c="grey", lw=0.8)
        label = f"seed {part}" if each_seed else part
        ax.set_title(f"{label}: {metric}" if label else metric, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("env steps (thousands)")
    handles = {}
    for ax in axes.ravel():
        for h in ax.get_lines():
            if not h.get_label().startswith("_"):
                handles.setdefault(h.get_label(), h)
    fig.legend(handles.values(), handles.keys(), fontsize=8, loc="lower center", ncol=ncol)
    band = "one line per seed" if each_seed else "mean, band: 95% bootstrap interval of the mean over runs"
    fig.suptitle(f"{title}{': ' if title else ''}{band}", fontsize=10)
    fig.tight_layout(rect=(0, legend_in / height, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_final(groups: dict[str, list[Run]], metric: str, path: Path, *, rows: list[str] | None = None,
               title: str = "", reps: int = 2000, value: str = "final") -> None:
    """Final values: per group (x) a dot per run, the IQM (bar) and its 95% bootstrap interval
    (whisker); one panel per value of the ``rows`` keys. ``value`` names the runs' values on the axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = facets(groups, rows) if rows else [""]
    names = list(groups)
    n_cols = min(len(values), 4)  # panels wrap after four a row
    n_rows = -(-len(values) // n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(0.55 * len(names) * n_cols + 1.5 * n_cols + 1, 3.8 * n_rows),
                             squeeze=False, sharey=shared_axes(rows))
    for ax in axes.ravel()[len(values):]:
        ax.set_visible(False)
    for ax, part in zip(axes.ravel(), values):
        for i, name in enumerate(names):
            runs = [r for r in groups[name] if not rows or facet(r, rows) == part]
            vals = [r.final[metric] for r in runs if not math.isnan(r.final.get(metric, math.nan))]
            if not vals:
                continue
            centre = iqm(vals)
            lo, hi = bootstrap_ci(vals, reps=reps)
            ax.bar(i, centre, 0.7, color=plt.cm.tab10(i % 10), alpha=0.6)
            ax.errorbar(i, centre, yerr=[[centre - lo], [hi - centre]], color="k", capsize=3, lw=1)
            ax.scatter(i + np.linspace(-0.15, 0.15, len(vals)), vals, color="k", s=9, zorder=3)
        ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=7)
        ax.set_title(part or metric, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    for row in axes:
        row[0].set_ylabel(f"{value} {metric}")
    fig.suptitle(f"{title}{': ' if title else ''}IQM (bar), 95% bootstrap interval, dots: runs", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def heatmap_cells(runs: list[Run], x: str, y: str, metric: str, xs: list[str] | None = None,
                  ys: list[str] | None = None) -> tuple[list[str], list[str], np.ndarray, np.ndarray]:
    """The x and y values (in order of value; or the given ones), the IQM of ``metric``'s final values per
    (y, x) cell (NaN: no run) and each cell's run count."""
    xs = xs if xs is not None else sorted({r.key(x) for r in runs}, key=_value_order)
    ys = ys if ys is not None else sorted({r.key(y) for r in runs}, key=_value_order)
    grid, count = np.full((len(ys), len(xs)), math.nan), np.zeros((len(ys), len(xs)), int)
    for j, yv in enumerate(ys):
        for i, xv in enumerate(xs):
            vals = [r.final[metric] for r in runs if r.key(x) == xv and r.key(y) == yv
                    and not math.isnan(r.final.get(metric, math.nan))]
            if vals:
                grid[j, i], count[j, i] = iqm(vals), len(vals)
    return xs, ys, grid, count


def plot_heatmap(groups: dict[str, list[Run]], metric: str, path: Path, x: str, y: str, *, title: str = "",
                 mark: Callable[[Run], bool] | None = None, mark_label: str = "", x_label: str = "",
                 y_label: str = "", value: str = "final") -> None:
    """One heat map per group: the IQM of ``metric``'s final values in each (x, y) cell, its value and run
    count written in it; ``mark`` hatches the cells whose (first) run it holds true for (e.g. a predicted
    failure region)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    every = [r for rs in groups.values() for r in rs]
    vals = [v for v in (r.final.get(metric, math.nan) for r in every) if not math.isnan(v)]
    if not vals:
        raise ConfigError(f"--heatmap: no run has a final value of '{metric}'")
    lo, hi = min(vals), max(vals)
    if not hi > lo:
        hi = lo + 1.0
    names = list(groups)
    n_cols = min(len(names), 4)
    n_rows = -(-len(names) // n_cols)
    xs_all, ys_all, _, _ = heatmap_cells(every, x, y, metric)
    w = max(3.2, 0.62 * len(xs_all) + 1.4)
    height = 0.5 * len(ys_all) + 1.4  # per row of panels
    # a row's title and the x label above it need about 0.8 in between the panels, whatever their height
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(w * n_cols + 1.2, height * n_rows + 0.6), squeeze=False,
                             gridspec_kw={"hspace": 0.8 / max(height - 0.8, 0.5)})
    for ax in axes.ravel()[len(names):]:
        ax.set_visible(False)
    image = None
    for ax, name in zip(axes.ravel(), names):
        xs, ys, grid, count = heatmap_cells(groups[name], x, y, metric, xs_all, ys_all)  # one grid for every panel
        image = ax.imshow(grid, origin="lower", cmap="viridis", vmin=lo, vmax=hi, aspect="auto")
        for j, yv in enumerate(ys):
            for i, xv in enumerate(xs):
                if count[j, i]:
                    ax.text(i, j, f"{grid[j, i]:.2f}\n({count[j, i]})", ha="center", va="center", fontsize=6.5,
                            color="w" if grid[j, i] < lo + 0.6 * (hi - lo) else "k")
                cell = [r for r in groups[name] if r.key(x) == xv and r.key(y) == yv]
                if mark is not None and cell and mark(cell[0]):
                    ax.add_patch(plt.Rectangle((i - 0.5, j - 0.5), 1, 1, fill=False, hatch="///", ec="r", lw=0))
        ax.set_xticks(range(len(xs)), xs, fontsize=7)
        ax.set_yticks(range(len(ys)), ys, fontsize=7)
        ax.set_xlabel(x_label or x, fontsize=8)
        ax.set_ylabel(y_label or y, fontsize=8)
        ax.set_title(name, fontsize=9)
    if image is not None:
        fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.8, label=f"{value} {metric} (IQM)")
    note = f"; hatched: {mark_label}" if mark is not None and mark_label else ""
    fig.suptitle(f"{title}{': ' if title else ''}IQM of {value} {metric} per cell (runs){note}", fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def commit_note(runs: list[Run]) -> str:
    """One line: the commit(s) the runs come from and how many record none."""
    commits = sorted({r.key("commit")[:10] for r in runs if r.key("commit") != NO_COMMIT})
    missing = sum(r.key("commit") == NO_COMMIT for r in runs)
    dirty = sum(r.key("dirty") == "True" for r in runs)
    text = ("commit " if len(commits) == 1 else "commits ") + ", ".join(commits) if commits else "no commit recorded"
    if dirty:
        text += f" ({dirty} with uncommitted changes)"
    if missing and commits:
        text += f"; {missing} of {len(runs)} runs record no commit"
    return f"Code: {text}.\n"


def compare(sources: Sequence[str | Path], by: str | None = "algo", metrics: str | None = None,
            where: Sequence[str] = (), out: str | Path | None = None, png: str | Path | None = None,
            table: str | Path | None = None, tidy: str | Path | None = None, each_seed: bool = False,
            rows: str | None = None, target: float | None = None, title: str = "", reps: int = 2000,
            final_png: str | Path | None = None, heatmap: str | None = None,
            heatmap_png: str | Path | None = None, quiet: bool = False, finished: bool = False,
            last: int | None = None) -> str:
    """The command: returns (and unless ``quiet`` prints) the final-value table with its code line.
    ``finished``: leave out the runs without a final evaluation (stopped, or still running). ``last``: a
    run's value is the mean of its last ``last`` logged values of each metric (table, figures, heat map)."""
    if not sources:
        raise ConfigError("compare: name at least one run directory, folder of runs or tidy table")
    runs = load_sources(sources)
    if not runs:
        raise ConfigError("compare: the sources hold no run with metrics")
    runs = select(runs, list(where))
    if finished:
        runs = [r for r in runs if not r.stopped]
        if not runs:
            raise ConfigError("compare --finished: none of the selected runs finished")
    by_keys = parse_keys(by, runs, "--by")
    row_keys = parse_keys(rows, runs, "--rows")
    heat_keys = parse_keys(heatmap, runs, "--heatmap")
    if heatmap is None and heatmap_png is not None:
        raise ConfigError("--heatmap-png: name the two keys with --heatmap X,Y")
    if heatmap is not None:
        if len(heat_keys) != 2:
            raise ConfigError(f"--heatmap: expected two keys X,Y, got '{heatmap}'")
        if heatmap_png is None and out is None:
            raise ConfigError("--heatmap: say where the figure goes (--heatmap-png F or --out DIR)")
        heatmap_png = heatmap_png or Path(out) / "heatmap.png"
    metric_list = [m.strip() for m in (metrics or ",".join(DEFAULT_METRICS)).split(",") if m.strip()]
    check_metrics(metric_list, runs)
    groups = group(runs if last is None else last_mean(runs, metric_list, last), by_keys)
    value = "final" if last is None else f"mean of last {last}"
    text = final_table(groups, by_keys, metric_list, reps=reps, last=last) + "\n" + commit_note(runs)
    if out is not None:
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise ConfigError(f"--out: '{out}' is not a directory")
        png = png or out / "curves.png"
        table = table or out / "table.md"
        tidy = tidy or out / "runs.csv"
    if png is not None:
        plot_curves(groups, metric_list, Path(png), each_seed=each_seed, rows=row_keys, target=target, title=title)
    if final_png is not None:
        plot_final(groups, metric_list[0], Path(final_png), rows=row_keys, title=title, reps=reps, value=value)
    if heatmap is not None:
        plot_heatmap(groups, metric_list[0], Path(heatmap_png), *heat_keys, title=title, value=value)
    if table is not None:
        Path(table).parent.mkdir(parents=True, exist_ok=True)
        Path(table).write_text(text)
    if tidy is not None:
        write_tidy(Path(tidy), runs)
    if not quiet:
        print(text, end="")
        for label, path in (("curves", png), ("final values", final_png),
                            ("heat map", heatmap_png if heatmap is not None else None), ("table", table),
                            ("tidy table", tidy)):
            if path is not None:
                print(f"{label}: {path}")
        missing = sum(r.key("commit") == NO_COMMIT for r in runs)
        if missing:
            print(f"compare: note: {missing} of {len(runs)} runs record no commit (written before provenance "
                  "was recorded): their code version is unknown", file=sys.stderr)
    return text
