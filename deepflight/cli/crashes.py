"""``deepflight crashes``: fly a policy and take each of its crashes apart (see
:mod:`deepflight.policy.crashes`)."""
from __future__ import annotations

import argparse
import json
import os
import sys

from deepflight.cli.options import add_forest_option, add_looks_option
from deepflight.common.seeds import EVAL_SEED_BASE


def configure(p: argparse.ArgumentParser) -> None:
    from deepflight.policy.crashes import LOOKBACK_STEPS

    p.add_argument("--policy", required=True, metavar="POLICY",
                   help="a model file (.pt, .ts, .onnx) or a baseline name, as for deepflight eval")
    p.add_argument("--episodes", type=int, default=50, help="episodes to fly (default: 50)")
    p.add_argument("--seed", type=int, default=EVAL_SEED_BASE,
                   help=f"seed of the first episode; episode i flies forest seed+i (default: {EVAL_SEED_BASE})")
    add_forest_option(p)
    add_looks_option(p)
    p.add_argument("--lookback", type=int, nargs="+", default=list(LOOKBACK_STEPS), metavar="K",
                   help="hand the planner control K policy steps (0.1 s each) before each crash "
                        f"(default: {' '.join(map(str, LOOKBACK_STEPS))})")
    p.add_argument("--json", metavar="OUT.json", help="write the summary and every crash")
    p.add_argument("--no-progress", action="store_true", help="no progress line")


def main(args) -> int:
    from deepflight.policy.baselines import make_policy
    from deepflight.policy.crashes import anatomy, command_stats, fly, format_summary, summarize
    from deepflight.sim.config import EnvConfig, forest_config
    from deepflight.sim.env import ForestEnv

    try:
        if args.episodes < 1:
            raise ValueError(f"--episodes {args.episodes}: must be >= 1")
        if args.seed < 0:
            raise ValueError(f"--seed {args.seed}: must be >= 0")
        bad = [k for k in args.lookback if k < 1]
        if bad:
            raise ValueError(f"--lookback {bad[0]}: must be >= 1 step")
        if args.json and not os.path.isdir(os.path.dirname(os.path.abspath(args.json))):
            raise ValueError(f"cannot write {args.json}: its folder does not exist")
        policy = make_policy(args.policy)
    except ValueError as e:
        print(f"deepflight crashes: error: {e}", file=sys.stderr)
        return 2
    lookbacks = tuple(sorted(set(args.lookback)))
    env = ForestEnv(EnvConfig(forest=forest_config(args.forest), looks=args.looks or "plain"))
    crashes, flights = [], []
    try:
        for i in range(args.episodes):
            seed = args.seed + i
            actions, info = fly(env, policy, seed)
            flights.append(actions)
            if info["crashed"]:
                crashes.append(anatomy(env, seed, actions, info["obstacles_encountered"], lookbacks=lookbacks))
            if not args.no_progress:
                print(f"\repisode {i + 1}/{args.episodes}: {len(crashes)} crashes", end="", file=sys.stderr, flush=True)
    finally:
        if not args.no_progress:
            print(file=sys.stderr)
        env.close()
    summary = summarize(crashes, args.episodes, lookbacks, command_stats(flights, env.config))
    summary.update(policy=args.policy, seed=args.seed, forest=env.config.forest.name, looks=env.config.looks)
    print(format_summary(summary))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=1)
        print(f"wrote {args.json}")
    return 0
