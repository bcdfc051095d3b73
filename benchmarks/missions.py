"""The mission table of the goal task (SPEC §1; issue 28): missions to a goal 100 m from the
start at a bearing drawn from the seed, over the evaluation forests, for

* ``straight-to-goal`` — what the autopilot alone does: turns toward the goal, blind to trees;
* the learned policy with the goal — the model's Q-values and the goal by a fixed rule
  (:func:`deepflight.common.goal.goal_action`), once per ``--weights`` value;
* ``expert`` — the privileged planner steering to the goal while it avoids (an upper bound),

in both forests (``paper`` and ``dense``). It prints, per forest: reached without a
collision, collided, timed out, mean time and mean path length over the straight line (of
the missions reached), and writes every summary, with each mission, to ``--json``.

Targets (issue 28): in the paper forest over 200 forests at least 95 % reached without a
collision (goal 98 %) and a mean path of at most 1.3 times the straight line. Example (the
run recorded in docs/missions.md):
    python benchmarks/missions.py --episodes 200 --forest paper dense --workers 2 --json models/missions.json
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import sys
import time
from dataclasses import replace

from deepflight.common.goal import DEFAULT_WEIGHT
from deepflight.common.seeds import EVAL_SEED_BASE
from deepflight.policy import evaluate as ev
from deepflight.policy.baselines import is_model_path, make_policy, policy_label
from deepflight.common.modelfile import file_sensor
from deepflight.sim.config import EnvConfig, GoalConfig, forest_config

MODEL = os.path.join(os.path.dirname(__file__), "..", "models", "dqn.ts")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=200, help="missions per policy and forest (default: 200)")
    ap.add_argument("--seed", type=int, default=EVAL_SEED_BASE,
                    help=f"first forest seed, the evaluation forests' (default: {EVAL_SEED_BASE})")
    ap.add_argument("--forest", nargs="+", default=["paper", "dense"], help="forests (default: paper dense)")
    ap.add_argument("--goal", type=float, default=100.0, help="the goal's distance in metres (default: 100)")
    ap.add_argument("--model", default=os.path.normpath(MODEL), help="the learned policy (default: models/dqn.ts)")
    ap.add_argument("--weights", type=float, nargs="+", default=[DEFAULT_WEIGHT],
                    help=f"the goal rule's weights for the model (default: {DEFAULT_WEIGHT:g})")
    ap.add_argument("--policies", nargs="+", default=["straight-to-goal", "model", "expert"],
                    help="which rows: straight-to-goal, model, expert, or another baseline (default: all three)")
    ap.add_argument("--workers", type=int, default=1, help="processes (default: 1)")
    ap.add_argument("--json", metavar="OUT.json", help="write the summaries and every mission")
    ap.add_argument("--plot", metavar="OUT.png",
                    help="draw every policy's path in the first --plot-count forests of each forest kind")
    ap.add_argument("--plot-count", type=int, default=3, help="forests drawn by --plot (default: 3)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args()
    if args.episodes < 1 or args.workers < 1:
        ap.error("--episodes and --workers must be >= 1")
    try:
        goal = GoalConfig(distance_m=args.goal)
        if "model" in args.policies and not is_model_path(args.model):
            raise ValueError(f"--model {args.model}: not a model file")
        # the env feeds the sensor the model reads (its record's); the baselines fly the same missions
        sensor = file_sensor(args.model) if "model" in args.policies else "rgb"
        configs = [replace(EnvConfig(forest=forest_config(f), sensor=sensor), goal=goal) for f in args.forest]
        runs = []  # (policy name, goal weight)
        for p in args.policies:
            runs += [(args.model, w) for w in args.weights] if p == "model" else [(p, None)]
        for name, w in runs:
            make_policy(name, w)  # a bad name, file or weight fails before any mission
    except ValueError as e:
        print(f"missions.py: error: {e}", file=sys.stderr)
        return 2

    t0 = time.time()
    out = {"command": " ".join(["python", "benchmarks/missions.py"] + sys.argv[1:]), "platform": platform.platform(),
           "sensor": sensor, "episodes": args.episodes, "seed": args.seed, "goal": vars(goal), "forests": {}}
    tables, drawn = [], []
    keep = args.plot_count if args.plot else 0
    for config in configs:
        summaries, kept = [], []
        for name, w in runs:
            label = policy_label(name, w)
            t = time.time()
            results = ev.evaluate(functools.partial(make_policy, name, w), args.episodes, args.seed, config,
                                  workers=args.workers, progress=not args.no_progress, keep_paths=keep,
                                  label=f"{config.forest.name}: {label}")
            kept.append((label, results[:keep]))
            s = ev.summarize(label, results, args.seed, config)
            s["goal_weight"] = w
            s["wall_s"] = round(time.time() - t, 1)
            summaries.append(s)
            print(f"{config.forest.name} {label}: {s['mission']}", flush=True)
        tables.append(ev.format_mission_table(summaries))
        drawn.append((config, kept))
        out["forests"][config.forest.name] = summaries
        if args.json:  # after each forest: a long run leaves what it measured so far
            ev.write_json(out, args.json)
    out["wall_s"] = round(time.time() - t0, 1)
    print()
    print("\n\n".join(tables))
    print(f"\n{args.episodes} missions per row, forests seeds {args.seed}..{args.seed + args.episodes - 1}, "
          f"{out['wall_s']:.0f} s")
    if args.json:
        ev.write_json(out, args.json)
        print(f"wrote {args.json}")
    if args.plot:
        plot_paths(drawn, args.plot)
        print(f"wrote {args.plot}")
    return 0


def plot_paths(drawn, path: str) -> None:
    """One row per forest kind, one panel per forest: every policy's path to the same goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from deepflight.sim.forest import scripted_forest
    from deepflight.sim.topdown import draw_topdown

    cols = max(len(kept[0][1]) for _, kept in drawn)
    fig, axes = plt.subplots(len(drawn), cols, figsize=(4.4 * cols, 4.4 * len(drawn)), squeeze=False)
    for row, (config, kept) in zip(axes, drawn):
        for k, ax in enumerate(row):
            eps = [(label, results[k]) for label, results in kept if k < len(results)]
            if not eps:
                ax.axis("off")
                continue
            cyl = {c for _, r in eps for c in r.cylinders}  # each kept its own neighbourhood of one forest
            r0 = eps[0][1]
            draw_topdown(ax, scripted_forest(sorted(cyl), config.forest.cylinder_height_m), [r.path for _, r in eps],
                         crashed=[r.crashed for _, r in eps], goal=r0.mission["goal"],
                         arrival_radius_m=config.goal.arrival_radius_m,
                         labels=[f"{label}: " + ("reached" if r.mission["reached"] else "crash" if r.crashed
                                                 else "timed out") for label, r in eps])
            ax.set_title(f"{config.forest.name}, seed {r0.seed}", fontsize=9)
            ax.legend(fontsize=6.5, loc="best", framealpha=0.6)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
