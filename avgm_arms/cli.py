"""Command line: ``avgm-arms rollout|record|train|eval ...``.

argparse (standard library) parses; every subcommand is a function ``(args) -> int``. Expected
user errors (:class:`ConfigError`, bad actions, missing files) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys

from avgm_arms.config import ConfigError
from avgm_arms.envs.base import PhysicsError


def cmd_rollout(args: argparse.Namespace) -> int:
    from avgm_arms.config import parse_overrides
    from avgm_arms.envs import make_env
    from avgm_arms.rollout import make_policy, run_episodes

    env = make_env(args.config, **parse_overrides(args.overrides).get("env", {}))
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

    summary = train(args.config, args.overrides, out=args.out, resume=args.resume)
    print(json.dumps(summary), flush=True)
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from avgm_arms.train import evaluate_dir

    print(json.dumps(evaluate_dir(args.run_dir, args.episodes)), flush=True)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="avgm-arms", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("rollout", help="run episodes with a scripted or random policy")
    p.add_argument("config", help="YAML config (its env section is used) or a task name")
    p.add_argument("overrides", nargs="*", help="env.<field>=value overrides")
    p.add_argument("--policy", default="scripted", help="scripted | random")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_rollout)

    p = sub.add_parser("record", help="record episodes to a Rerun .rrd file")
    p.add_argument("source", help="a run directory (latest checkpoint, greedy) or a config / task name")
    p.add_argument("overrides", nargs="*", help="env.<field>=value overrides (config sources)")
    p.add_argument("--policy", default=None, help="scripted | random (config sources only)")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--out", required=True, help="output .rrd path")
    p.add_argument("--hz", type=float, default=50.0, help="frames per simulated second (co-lift)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("train", help="train a learner from a run config; prints summary.json")
    p.add_argument("config", nargs="?", help="run config YAML (optional with --resume)")
    p.add_argument("overrides", nargs="*", help="key=value overrides: algo=qmix seed=1 env.n_arms=3 ...")
    p.add_argument("--out", help="run directory (default runs/<task>__<algo>__<seed>__<time>)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval", help="greedy evaluation of a run's checkpoint, printed as JSON")
    p.add_argument("run_dir", help="a run directory written by train")
    p.add_argument("--episodes", type=int, default=None, help="default: the run's eval_episodes")
    p.set_defaults(func=cmd_eval)

    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"avgm-arms {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except PhysicsError as exc:
        print(f"avgm-arms {args.command}: simulation failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"avgm-arms {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
