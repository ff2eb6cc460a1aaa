"""Command line: ``avgm-arms rollout|record|train|eval|sweep|compare|config ...``, ``avgm-arms --help``.

argparse (standard library) parses; every subcommand is a function ``(args) -> int``. The project's
own errors print one line: :class:`ConfigError` (a bad config, argument, path or file) exits with
status 2, :class:`RunError` and :class:`PhysicsError` (a run that cannot go on) with 1, an
interruption (Ctrl-C or SIGTERM alike) with 130, a reader that closed stdout early (``| head``) quietly
with 141, as a command killed by SIGPIPE. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import select
import signal
import sys
import textwrap

from avgm_arms.config import ConfigError, Interrupted, RunError
from avgm_arms.envs.base import PhysicsError

MAX_SEED = 2**32 - 1


def _number(kind: type, ok, expected: str):
    """An argparse type: ``kind(text)`` that passes ``ok``, else 'expected ..., got ...'."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not ok(value):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return parse


positive_int = _number(int, lambda v: v >= 1, "a positive integer")
seed_int = _number(int, lambda v: 0 <= v <= MAX_SEED, f"an integer in [0, {MAX_SEED}]")
positive_float = _number(float, lambda v: math.isfinite(v) and v > 0, "a positive number")
jobs_int = _number(int, lambda v: 1 <= v <= 4096, "an integer in [1, 4096]")


def cmd_rollout(args: argparse.Namespace) -> int:
    from avgm_arms.config import env_overrides
    from avgm_arms.envs import make_env
    from avgm_arms.rollout import make_policy, run_episodes

    env = make_env(args.config, **env_overrides(args.overrides, "rollout"))
    act = make_policy(env, args.policy, seed=args.seed)
    for ep in run_episodes(env, act, args.episodes, seed=args.seed):
        print(json.dumps(ep), flush=True)
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    from avgm_arms.recording import record_episodes
    from avgm_arms.recording.sources import load_source

    env, act = load_source(args.source, args.policy, args.overrides, seed=args.seed)
    for ep in record_episodes(env, act, args.out, args.episodes, seed=args.seed, hz=args.hz):
        print(json.dumps(ep), flush=True)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from avgm_arms.train import train

    config, overrides = args.config, list(args.overrides)
    if args.resume is not None and config is not None and "=" in config and not config.endswith((".yaml", ".yml")):
        config, overrides = None, [config, *overrides]  # `train --resume DIR key=value ...`
    summary = train(config, overrides, out=args.out, resume=args.resume)
    print(json.dumps(summary), flush=True)
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from avgm_arms.train import evaluate_dir

    print(json.dumps(evaluate_dir(args.run_dir, args.episodes, args.overrides)), flush=True)
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from avgm_arms.compare import compare

    compare(args.sources, by=args.by, metrics=args.metric, where=args.where, out=args.out, png=args.png,
            table=args.table, tidy=args.csv, each_seed=args.each_seed, rows=args.rows, target=args.target,
            title=args.title, final_png=args.final_png, heatmap=args.heatmap, heatmap_png=args.heatmap_png,
            finished=args.finished, last=args.last)
    return 0


def split_args(algos: list[str], seeds: list[str]) -> tuple[list[str], list[int], list[str]]:
    """``--algos a b key=v``: key=value items after ``--algos`` / ``--seeds`` are overrides."""
    extra = [x for x in [*algos, *seeds] if "=" in x]
    algos = list(dict.fromkeys(a for a in algos if "=" not in a))
    out = []
    for s in seeds:
        if "=" in s:
            continue
        try:
            out.append(seed_int(s))
        except argparse.ArgumentTypeError as exc:
            raise ConfigError(f"--seeds: {exc}") from None
    if not algos:
        raise ConfigError("--algos: name at least one algorithm")
    if not out:
        raise ConfigError("--seeds: name at least one seed")
    return algos, list(dict.fromkeys(out)), extra


def cmd_sweep(args: argparse.Namespace) -> int:
    import shlex

    from avgm_arms.sweep import sweep

    algos, seeds, extra = split_args(args.algos, args.seeds)
    overrides = [*args.overrides, *extra]
    command = shlex.join(["avgm-arms", "sweep", args.config, *overrides, "--algos", *algos,
                          "--seeds", *map(str, seeds), *(x for g in args.grid for x in ("--grid", g)),
                          *(x for z in args.zip for x in ("--zip", *z)),
                          *(["--jobs", str(args.jobs)] if args.jobs else []),
                          *(["--address", args.address] if args.address else []), "--out", args.out,
                          *(["--plot-only"] if args.plot_only else [])])
    return sweep(args.config, algos, seeds, overrides, args.out, jobs=args.jobs, address=args.address,
                 plot_only=args.plot_only, command=command, connect_timeout=args.connect_timeout,
                 grid=args.grid, zips=args.zip)


def preset_summary(name: str) -> str:
    """One line from the resolved preset: task, agents, k, penalty; budget and gamma if it trains."""
    from avgm_arms.config import load_config_file
    from avgm_arms.envs import env_config
    from avgm_arms.run import resolve_config

    data = load_config_file(name)
    env = env_config(data["env"]).model_dump()
    n = env.get("n_arms", env.get("n_agents"))
    k = next((env[f] for f in ("min_lifters", "min_cooperators", "min_attackers") if f in env), None)
    what = f"{env['task']}{' ' + env['layout'] if 'layout' in env else ''}: {n} agents, k = {k or n}, " \
           f"P = {env['penalty']:g}"
    if "algo" not in data:
        return f"{what}; env only (train it with algo=NAME)"
    cfg = resolve_config(data)
    t = cfg.train
    return f"{what}; {cfg.algo}, {cfg.env_steps / 1000:g}k env steps, gamma {t.gamma:g}, " \
           f"{t.updates_per_collect} update{'s' * (t.updates_per_collect != 1)} per {t.n_envs} episodes"


def cmd_config(args: argparse.Namespace) -> int:
    import yaml

    from avgm_arms.config import deep_merge, load_config_file, parse_overrides, preset_names
    from avgm_arms.envs import env_config
    from avgm_arms.run import resolve_config

    if args.action == "list":
        names = preset_names()
        for name in names:
            print(f"{name:<{max(map(len, names))}}  {preset_summary(name)}")
        return 0
    data = deep_merge(load_config_file(args.config), parse_overrides(list(args.overrides)))
    if "algo" in data:
        resolved = resolve_config(data).model_dump(exclude={"provenance"})
        resolved["env"] = {"task": resolved["env"].pop("task"), **resolved["env"]}
        header = f"# {args.config}, resolved: what `avgm-arms train` would run"
    else:  # an env section alone (the grid task presets): rollout and record play it; train needs algo=
        if "env" not in data:
            raise ConfigError(f"{args.config}: no env section and no algo: not a run or env config")
        env = env_config(data["env"]).model_dump()
        resolved = {"env": {"task": env.pop("task"), **env}}
        header = (f"# {args.config}, resolved: an env config (rollout, record); "
                  "train it with algo=NAME, e.g. algo=avgm")
    print(header)
    print(yaml.safe_dump(resolved, sort_keys=False), end="")
    return 0


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block): ``avgm-arms train: error: ...``, status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


DESCRIPTION = """\
Cooperative multi-arm manipulation (MuJoCo co-lift), grid-world (MAgent2) and matrix-game tasks, with
AVGM (Liu et al., AAMAS 2023) and value-decomposition baselines. CONFIG is a YAML file or the name of a
shipped preset (avgm-arms config list); key=value arguments override its fields."""

EXAMPLES = """\
examples:
  avgm-arms config list                                  the shipped presets
  avgm-arms train colift_2arms                           train AVGM on 2-arm co-lift (runs/...)
  avgm-arms train colift_2arms algo=qmix seed=1 env.n_arms=3
  avgm-arms config show colift_4arms_48k train.gamma=0.99   the resolved config, no training
  avgm-arms eval runs/RUN                                greedy evaluation of a run's checkpoint
  avgm-arms record runs/RUN --episodes 2 --out run.rrd   then: rerun run.rrd (or rerun --web-viewer run.rrd)
  avgm-arms rollout colift --policy scripted             the scripted team on the task's defaults
  avgm-arms sweep colift_2arms --algos avgm qmix --seeds 0 1 2 --out sweeps/c2
  avgm-arms compare sweeps/c2 --by algo --each-seed --png c2.png   curves, IQM table, tidy table

avgm-arms COMMAND --help shows a command's arguments and examples."""


def _sub(sub, name: str, help: str, examples: list[str]) -> argparse.ArgumentParser:
    epilog = "examples:\n" + "\n".join(textwrap.indent(e, "  ") for e in examples)
    return sub.add_parser(name, help=help, description=help[:1].upper() + help[1:] + ".", epilog=epilog,
                          formatter_class=argparse.RawDescriptionHelpFormatter)


def build_parser() -> argparse.ArgumentParser:
    from avgm_arms import __version__

    parser = Parser(prog="avgm-arms", description=DESCRIPTION, epilog=EXAMPLES,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"avgm-arms {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = _sub(sub, "rollout", "run episodes with a scripted or random policy, one JSON line each",
             ["avgm-arms rollout colift --policy scripted --episodes 2",
              "avgm-arms rollout colift_beam_8arms env.penalty=0.5 --policy random"])
    p.add_argument("config", metavar="CONFIG", help="a config file or preset (its env section is used) or a task name")
    p.add_argument("overrides", nargs="*", metavar="env.FIELD=VALUE", help="env overrides")
    p.add_argument("--policy", default="scripted", choices=("scripted", "random"))
    p.add_argument("--episodes", type=positive_int, default=3)
    p.add_argument("--seed", type=seed_int, default=0)
    p.set_defaults(func=cmd_rollout)

    p = _sub(sub, "record", "record episodes to a Rerun .rrd file",
             ["avgm-arms record runs/RUN --episodes 2 --out greedy.rrd",
              "avgm-arms record colift_4arms --policy scripted --out colift.rrd",
              "rerun colift.rrd            (or, with no display: rerun --web-viewer colift.rrd)"])
    p.add_argument("source", metavar="SOURCE",
                   help="a run directory (latest checkpoint, greedy), or a config file, preset or task name")
    p.add_argument("overrides", nargs="*", metavar="env.FIELD=VALUE",
                   help="env overrides (for a run: play it on another env)")
    p.add_argument("--policy", default=None, choices=("scripted", "random"), help="config sources only")
    p.add_argument("--episodes", type=positive_int, default=1)
    p.add_argument("--out", required=True, help="output .rrd path")
    p.add_argument("--hz", type=positive_float, default=50.0, help="frames per simulated second (co-lift)")
    p.add_argument("--seed", type=seed_int, default=0)
    p.set_defaults(func=cmd_record)

    p = _sub(sub, "train", "train a learner from a run config; prints the summary as JSON",
             ["avgm-arms train colift_2arms",
              "avgm-arms train colift_4arms_48k seed=2 --out runs/c4_s2",
              "avgm-arms train my_config.yaml algo=qmix env.n_arms=3 train.logger=csv,tensorboard,wandb",
              "avgm-arms train --resume runs/c4_s2 env_steps=96000"])
    p.add_argument("config", nargs="?", metavar="CONFIG", help="a config file or preset name (optional with --resume)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                   help="overrides: algo=qmix seed=1 env.n_arms=3 train.lr=0.001 ...")
    p.add_argument("--out", help="run directory (default runs/TASK__ALGO__SEED__TIME)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    p.set_defaults(func=cmd_train)

    p = _sub(sub, "eval", "greedy evaluation of a run's checkpoint, printed as JSON",
             ["avgm-arms eval runs/RUN", "avgm-arms eval runs/RUN env.n_arms=5 --episodes 64   (zero-shot transfer)"])
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory written by train")
    p.add_argument("overrides", nargs="*", metavar="env.FIELD=VALUE", help="evaluate on another env (env.n_arms=5)")
    p.add_argument("--episodes", type=positive_int, default=None, help="default: the run's eval_episodes")
    p.set_defaults(func=cmd_eval)

    p = _sub(sub, "sweep", "train algorithms x seeds (x a grid of any config keys) of one config as Ray tasks; "
             "table and curves",
             ["avgm-arms sweep colift_2arms --algos avgm qmix vdn --seeds 0 1 2 --out sweeps/c2",
              "avgm-arms sweep grid_lift_60k env.penalty=0 --out sweeps/grid_p0 --jobs 4",
              "avgm-arms sweep colift_2arms --grid env.penalty=0,0.3,1 --zip env.n_arms=2,4 env.min_lifters=2,3 \\\n"
              "    --algos avgm qmix --out sweeps/map   # 3 x 2 cells: runs/env.penalty=0.3,env.n_arms=4,env.min_lifters=3/"])
    p.add_argument("config", metavar="CONFIG", help="a config file or preset name shared by every run")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="overrides for every run")
    p.add_argument("--algos", nargs="+", default=["avgm", "qmix", "vdn", "iql", "ow_qmix", "cw_qmix", "qplex"])
    p.add_argument("--seeds", nargs="+", default=["0", "1", "2"], help="integers (default 0 1 2)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                   help="one axis of the grid: any config key and its values (repeatable: the cartesian product)")
    p.add_argument("--zip", action="append", nargs="+", default=[], metavar="KEY=V1,V2",
                   help="keys paired value by value, all with as many values (repeatable); "
                   "an axis of the grid together")
    p.add_argument("--out", required=True, help="sweep folder: runs/ALGO__SEED/ (with --grid or --zip "
                   "runs/CELL/ALGO__SEED/), table.md, curves.png")
    p.add_argument("--jobs", type=jobs_int, default=None,
                   help="runs at a time (default: every core of the local Ray, or the cluster's CPUs)")
    p.add_argument("--address", default=None, help="an existing Ray cluster (default: start a local Ray)")
    p.add_argument("--connect-timeout", type=positive_float, default=60.0, metavar="SECONDS",
                   help="with --address: how long to wait for the cluster to answer (default 60)")
    p.add_argument("--plot-only", action="store_true", help="rebuild table and curves, train nothing")
    p.set_defaults(func=cmd_sweep)

    p = _sub(sub, "compare", "curves, a final-value table (IQM with its bootstrap interval) and the tidy table "
             "of runs, sweeps or tidy tables",
             ["avgm-arms compare sweeps/c2 --out sweeps/c2",
              "avgm-arms compare results/grid/runs.csv --by folder,algo --where algo=avgm,qmix --each-seed",
              "avgm-arms compare runs/a runs/b --by env.task,algo --metric eval_lone_lift_rate --png c.png"])
    p.add_argument("sources", nargs="+", metavar="RUN_OR_SWEEP_DIR_OR_CSV",
                   help="run directories, folders searched for them, or tidy tables (.csv)")
    p.add_argument("--by", default="algo", help="comma-separated keys to group by: algo, env.penalty, "
                   "train.gamma, folder, seed, ... (default: algo)")
    p.add_argument("--metric", default=None, help="comma-separated metrics.csv columns "
                   "(default: eval_return_per_agent,eval_success_rate)")
    p.add_argument("--where", action="append", default=[], metavar="KEY=V1,V2",
                   help="keep the runs whose KEY is one of the values (repeatable; all must hold)")
    p.add_argument("--finished", action="store_true", help="only the runs that finished (a summary.json; a tidy "
                   "table's phase final), not the ones stopped or still running")
    p.add_argument("--last", type=int, default=None, metavar="K", help="a run's value in the table and the "
                   "final-value figures: the mean of its last K evaluations instead of the final one")
    p.add_argument("--each-seed", action="store_true", help="one panel per seed instead of mean and band")
    p.add_argument("--rows", default=None, help="keys whose values get one figure row each (e.g. env.task)")
    p.add_argument("--target", type=float, default=None, help="draw this value as a dashed line")
    p.add_argument("--title", default="", help="figure title")
    p.add_argument("--out", default=None, help="folder for curves.png, table.md and runs.csv")
    p.add_argument("--png", default=None, help="the curves here (overrides --out's)")
    p.add_argument("--table", default=None, help="the Markdown table here (overrides --out's)")
    p.add_argument("--csv", default=None, help="the tidy table here (overrides --out's)")
    p.add_argument("--final-png", default=None, help="also draw the final values of the first --metric "
                   "(dots: runs; bar and whisker: IQM and its 95%% interval) here")
    p.add_argument("--heatmap", default=None, metavar="X,Y", help="also a heat map per --by group of the first "
                   "--metric's final IQM over two keys, e.g. env.penalty,env.n_arms")
    p.add_argument("--heatmap-png", default=None, help="the heat map here (default: --out's heatmap.png)")
    p.set_defaults(func=cmd_compare)

    p = _sub(sub, "config", "list the shipped presets, or print a config resolved (extends, defaults, overrides)",
             ["avgm-arms config list",
              "avgm-arms config show grid_lift_330k_gamma09_upc24",
              "avgm-arms config show colift_2arms algo=qmix env.n_arms=3 > my_config.yaml"])
    csub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    q = csub.add_parser("list", help="the shipped presets, one line each")
    q.set_defaults(func=cmd_config)
    q = csub.add_parser("show", help="print the resolved config as YAML, without training")
    q.add_argument("config", metavar="CONFIG", help="a config file or preset name")
    q.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="overrides, as for train")
    q.set_defaults(func=cmd_config)

    return parser


def _interrupt(signum, frame):
    raise KeyboardInterrupt  # SIGTERM (a scheduler, `kill`) stops a command the way Ctrl-C does


def _stdout_closed() -> bool:
    """Whether stdout's reader has gone (``avgm-arms compare ... | head``): a pipe whose read end is
    closed polls as an error. If so, stdout is pointed at /dev/null so that the interpreter's own flush
    at exit does not raise again."""
    try:
        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        gone = any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poll.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll (Windows) or no real stdout: assume it
        gone = True
    if gone:
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return gone


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    # key=value overrides may follow the options too (`eval RUN --episodes 8 env.n_arms=4`)
    unknown = [e for e in extra if e.startswith("-") or "=" not in e]
    if unknown or (extra and not hasattr(args, "overrides")):
        parser.error(f"unrecognized arguments: {' '.join(unknown or extra)}")
    if extra:
        args.overrides = [*(args.overrides or []), *extra]
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"avgm-arms {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except PhysicsError as exc:
        print(f"avgm-arms {args.command}: simulation failed: {exc}", file=sys.stderr)
        return 1
    except RunError as exc:
        print(f"avgm-arms {args.command}: stopped: {exc}", file=sys.stderr)
        return 130 if isinstance(exc, Interrupted) else 1
    except KeyboardInterrupt:
        print(f"avgm-arms {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        if not _stdout_closed():
            raise  # a pipe of the program's own (a worker, a socket): a bug or a crash elsewhere
        return 141
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
