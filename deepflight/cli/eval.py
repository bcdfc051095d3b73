"""``deepflight eval``: evaluate policies and print the paper's Table I beside ours."""
from __future__ import annotations

import argparse
import contextlib
import functools
import os
import sys

from deepflight.cli.options import add_forest_option, add_looks_option, add_ray_option
from deepflight.common.seeds import EVAL_SEED_BASE  # training draws its forests below it


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", nargs="+", default=None, metavar="POLICY",
                   help="one or more of: straight, random, expert and expert-fov (a privileged planner that reads "
                        "the map, or only what the camera saw: upper bounds), or a model file: a checkpoint (.pt), "
                        "TorchScript (.ts) or ONNX (.onnx), e.g. models/dqn.ts (default: straight)")
    p.add_argument("--episodes", type=int, default=50, help="episodes per policy (default: 50, as the paper)")
    p.add_argument("--seed", type=int, default=EVAL_SEED_BASE,
                   help=f"seed of the first episode; episode i flies forest seed+i (default: {EVAL_SEED_BASE})")
    p.add_argument("--json", metavar="OUT.json", help="write the results (one policy: an object; several: a list)")
    p.add_argument("--plot", metavar="OUT.png", help="draw the collision-free curve (paper Fig. 8)")
    p.add_argument("--trajectories", metavar="OUT.png",
                   help="draw top-down paths of the first episodes (paper Fig. 9); first policy only")
    p.add_argument("--trajectory-count", type=int, default=6, help="episodes drawn by --trajectories (default: 6)")
    add_forest_option(p)
    add_looks_option(p)
    p.add_argument("--density", type=float, default=None,
                   help="with --forest dense: override its density (cylinders per m²); default: the calibrated value")
    p.add_argument("--workers", type=int, default=None,
                   help="processes running episodes in parallel (default: 1); with --ray, episodes in flight at "
                        "once (default: the cluster's CPUs)")
    add_ray_option(p, "every episode as a Ray task (the same episodes, whatever the workers)")
    p.add_argument("--curves", metavar="RUN_DIR", nargs="+",
                   help="draw train/test return, episode length and avoidance against steps from a training run "
                        "directory (paper Fig. 5-7); several: stages of one model (fast, then finetune), drawn "
                        "one after the other; alone, without --policy, evaluates nothing")
    p.add_argument("--curves-out", metavar="OUT.png",
                   help="where --curves draws (default: the last RUN_DIR/curves.png)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args) -> int:
    from dataclasses import replace

    from deepflight.policy import evaluate as ev
    from deepflight.policy.baselines import is_model_path, make_policy, policy_label
    from deepflight.sim.config import EnvConfig, forest_config

    curves_only = args.curves is not None and args.policy is None
    args.policy = args.policy or ["straight"]
    try:
        for run_dir in args.curves or []:
            if not os.path.isfile(os.path.join(run_dir, "metrics.jsonl")):
                raise ValueError(f"--curves {run_dir}: no metrics.jsonl there (not a training run directory)")
        if args.episodes < 1:
            raise ValueError(f"--episodes {args.episodes}: must be >= 1")
        if args.seed < 0:
            raise ValueError(f"--seed {args.seed}: must be >= 0")
        if args.workers is not None and not 1 <= args.workers <= (4096 if args.ray else 64):
            raise ValueError(f"--workers {args.workers}: must be in 1..{4096 if args.ray else 64}")
        if args.trajectory_count < 1:
            raise ValueError(f"--trajectory-count {args.trajectory_count}: must be >= 1")
        for name in args.policy:
            make_policy(name)  # a bad name or model file fails here, before any episode
        labels = [policy_label(name) for name in args.policy]
        config = EnvConfig(forest=forest_config(args.forest), looks=args.looks or "plain")
        if args.density is not None:
            if config.forest.layout != "poisson":
                raise ValueError(f"--density applies to a uniform forest (--forest dense), not to {config.forest.name!r}")
            config = replace(config, forest=replace(config.forest, density_per_m2=args.density))
        for path in (args.json, args.plot, args.trajectories):
            if path and not os.path.isdir(os.path.dirname(os.path.abspath(path))):
                raise ValueError(f"cannot write {path}: its folder does not exist")
    except ValueError as e:
        print(f"deepflight eval: error: {e}", file=sys.stderr)
        return 2

    if args.curves is not None:
        from deepflight.policy.curves import plot_curves

        out = args.curves_out or os.path.join(args.curves[-1], "curves.png")
        try:
            plot_curves(args.curves, out)
        except ValueError as e:
            print(f"deepflight eval: error: {e}", file=sys.stderr)
            return 2
        print(f"wrote {out}")
        if curves_only:
            return 0
    summaries, first_results = [], None
    with contextlib.ExitStack() as ray_up:
        run, factory, workers = ev.evaluate, (lambda name: functools.partial(make_policy, name)), args.workers or 1
        if args.ray is not None:
            from deepflight.scale.cluster import RayError, ray_session

            try:
                ray_up.enter_context(ray_session(args.ray, command="deepflight eval"))
            except RayError as e:
                print(f"deepflight eval: error: {e}", file=sys.stderr)
                return 2
            from deepflight.scale.eval import ShippedPolicy, evaluate as run

            factory, workers = ShippedPolicy, args.workers
        for i, (name, label) in enumerate(zip(args.policy, labels)):
            keep = args.trajectory_count if (args.trajectories and i == 0) else 0
            results = run(factory(name), args.episodes, args.seed, config, workers=workers,
                          progress=not args.no_progress, keep_paths=keep, label=label)
            summary = ev.summarize(label, results, args.seed, config)
            if is_model_path(name):
                summary["model_path"] = os.path.abspath(name)
                summary["paper"] = ev._paper_row("dqn")  # a trained model sits beside the paper's DQN
            summaries.append(summary)
            if i == 0:
                first_results = results
    print(ev.format_table(summaries))
    if args.json:
        ev.write_json(summaries[0] if len(summaries) == 1 else summaries, args.json)
        print(f"wrote {args.json}")
    if args.plot:
        ev.plot_collision_free(summaries, args.plot)
        print(f"wrote {args.plot}")
    if args.trajectories:
        ev.plot_trajectories(config, first_results, args.trajectories, title=f"{labels[0]} policy")
        print(f"wrote {args.trajectories}")
    return 0
