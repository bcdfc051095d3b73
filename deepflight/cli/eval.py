"""``deepflight eval``: evaluate policies and print the paper's Table I beside ours; with
``--goal``, missions to a goal point and their table (SPEC §1 goal task)."""
from __future__ import annotations

import argparse
import contextlib
import functools
import os
import sys

from deepflight.cli.options import add_forest_option, add_looks_option, add_ray_option
from deepflight.common.seeds import EVAL_SEED_BASE  # training draws its forests below it


def configure(p: argparse.ArgumentParser) -> None:
    from deepflight.common.goal import DEFAULT_WEIGHT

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
    p.add_argument("--envs-per-worker", type=int, default=1, metavar="K",
                   help="a model flies K forests side by side in each process, one batched forward pass per step: "
                        "the same results, faster (benchmarks/eval_speed.py; default: 1)")
    add_ray_option(p, "every episode as a Ray task (the same episodes, whatever the workers)")
    p.add_argument("--curves", metavar="RUN_DIR", nargs="+",
                   help="draw train/test return, episode length and avoidance against steps from a training run "
                        "directory (paper Fig. 5-7); several: stages of one model (fast, then finetune), drawn "
                        "one after the other; alone, without --policy, evaluates nothing")
    p.add_argument("--curves-out", metavar="OUT.png",
                   help="where --curves draws (default: the last RUN_DIR/curves.png)")
    g = p.add_argument_group("missions (the goal task, SPEC §1)")
    g.add_argument("--goal", type=float, nargs="?", const=100.0, default=None, metavar="DISTANCE_M",
                   help="every episode a mission to a goal this far from the start (alone: 100 m) at a bearing "
                        "drawn from the seed; prints the mission table (reached, collided, timed out, mean time, "
                        "path over the straight line) instead of Table I. Policies: straight-to-goal (the "
                        "autopilot: turns toward the goal, blind to trees), a model file (its Q-values and the "
                        "goal, --goal-weight), expert (the planner steering to the goal: an upper bound)")
    g.add_argument("--goal-radius", type=float, default=None, metavar="M",
                   help="arrival within this of the goal ends a mission (default: 2 m)")
    g.add_argument("--goal-weight", type=float, nargs="+", default=None, metavar="W",
                   help="a model's lean toward the goal: argmax Q(a) + W x |goal bearing| x (a turns toward the goal), "
                        f"W in Q units per radian (default: {DEFAULT_WEIGHT:g}, measured for models/dqn.ts); several: "
                        "each model flown with each")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _models_sensor(paths) -> str:
    """The sensor the evaluated models read (their records'; rgb without a model): one
    evaluation feeds one sensor, so models of two sensors are evaluated apart."""
    from deepflight.common.modelfile import file_sensor

    sensors = {p: file_sensor(p) for p in paths}
    if len(set(sensors.values())) > 1:
        raise ValueError("the models read different sensors (%s): evaluate each sensor's models in a run of its own"
                         % ", ".join(f"{p}: {s}" for p, s in sensors.items()))
    return next(iter(sensors.values()), "rgb")


def main(args) -> int:
    from dataclasses import replace

    from deepflight.policy import evaluate as ev
    from deepflight.sim.config import EnvConfig, forest_config

    from deepflight.common.goal import DEFAULT_WEIGHT, check_weight
    from deepflight.policy.baselines import GOAL_ONLY
    from deepflight.policy.baselines import is_model_path, make_policy, policy_label

    curves_only = args.curves is not None and args.policy is None
    args.policy = args.policy or (["straight-to-goal"] if args.goal is not None else ["straight"])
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
        if not 1 <= args.envs_per_worker <= 64:
            raise ValueError(f"--envs-per-worker {args.envs_per_worker}: must be in 1..64")
        if args.ray is not None and args.envs_per_worker != 1:
            raise ValueError("--envs-per-worker applies to local workers, not to --ray (one episode per task)")
        if args.trajectory_count < 1:
            raise ValueError(f"--trajectory-count {args.trajectory_count}: must be >= 1")
        if args.goal is None:
            for flag, given in (("--goal-radius", args.goal_radius), ("--goal-weight", args.goal_weight)):
                if given is not None:
                    raise ValueError(f"{flag} applies to missions: add --goal")
            needs = [n for n in args.policy if n in GOAL_ONLY]
            if needs:
                raise ValueError(f"--policy {needs[0]} flies to a goal: add --goal")
        weights = [None]
        if args.goal is not None:
            weights = [check_weight(w) for w in (args.goal_weight or [DEFAULT_WEIGHT])]
        # (name, goal weight, label): a model is flown once per weight, a baseline once
        runs = [(name, w, policy_label(name, w)) for name in args.policy
                for w in (weights if is_model_path(name) else [None])]
        for name, w, _ in runs:
            make_policy(name, w)  # a bad name or model file fails here, before any episode
        labels = [label for _, _, label in runs]
        config = EnvConfig(forest=forest_config(args.forest), looks=args.looks or "plain",
                           sensor=_models_sensor([name for name, _, _ in runs if is_model_path(name)]))
        if args.goal is not None:
            config = replace(config, goal=_goal_config(args))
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
        run, factory, workers = ev.evaluate, (lambda name, w: functools.partial(make_policy, name, w)), args.workers or 1
        batch = {"envs_per_worker": args.envs_per_worker}
        if args.ray is not None:
            from deepflight.scale.cluster import RayError, ray_session

            try:
                ray_up.enter_context(ray_session(args.ray, command="deepflight eval"))
            except RayError as e:
                print(f"deepflight eval: error: {e}", file=sys.stderr)
                return 2
            from deepflight.scale.eval import ShippedPolicy, evaluate as run

            factory, workers, batch = ShippedPolicy, args.workers, {}
        for i, (name, weight, label) in enumerate(runs):
            keep = args.trajectory_count if (args.trajectories and i == 0) else 0
            results = run(factory(name, weight), args.episodes, args.seed, config, workers=workers,
                          progress=not args.no_progress, keep_paths=keep, label=label, **batch)
            summary = ev.summarize(label, results, args.seed, config)
            if is_model_path(name):
                summary["model_path"] = os.path.abspath(name)
                summary["paper"] = ev._paper_row("dqn")  # a trained model sits beside the paper's DQN
            if weight is not None:
                summary["goal_weight"] = weight
            summaries.append(summary)
            if i == 0:
                first_results = results
    print(ev.format_mission_table(summaries) if config.goal is not None else ev.format_table(summaries))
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


def _goal_config(args):
    """The GoalConfig of ``--goal``/``--goal-radius``; ValueError naming the option."""
    from deepflight.sim.config import GoalConfig

    if not args.goal > 0:
        raise ValueError(f"--goal {args.goal:g}: the goal's distance must be > 0 m")
    if args.goal_radius is not None and not args.goal_radius > 0:
        raise ValueError(f"--goal-radius {args.goal_radius:g}: must be > 0 m")
    kw = {} if args.goal_radius is None else {"arrival_radius_m": args.goal_radius}
    try:
        return GoalConfig(distance_m=args.goal, **kw)
    except ValueError as e:
        raise ValueError(f"--goal {args.goal:g}: {e}") from None
