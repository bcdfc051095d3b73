"""Calibrate the density of the ``dense`` forest on the paper's Fig. 8 (SPEC §1).

It applies to the uniform (Poisson) layout only, so it takes no ``--forest``: the ``paper``
forest's density is fixed by the authors' grid (one cylinder per 6 × 5 m cell).

Target: 80 % of straight-line UAVs crash within 12 m, i.e. the Kaplan–Meier collision-free
probability at 12 m is 0.20 ± 0.05, over >= 500 episodes. Survival of a straight line in a
Poisson forest is exp(-density * swept area), so each round rescales the density by
ln(0.20) / ln(S(12 m)) and re-measures until S(12 m) is within --tolerance of 0.20.

Writes deepflight/sim/density_calibration.json (the record kept next to the default in
deepflight/sim/config.py) unless --no-write. Example:
    python benchmarks/calibrate_density.py --episodes 500 --workers 2
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from dataclasses import replace

from deepflight.policy import evaluate as ev
from deepflight.policy.baselines import RandomPolicy, StraightPolicy
from deepflight.common.seeds import BASELINE_SEED_BASE
from deepflight.sim.config import DEFAULT_DENSITY_PER_M2, FORESTS, EnvConfig

TARGET_S12 = 0.20
CALIBRATION_SEED = BASELINE_SEED_BASE  # its own seed range, apart from training and evaluation
OUT = os.path.join(os.path.dirname(__file__), "..", "deepflight", "sim", "density_calibration.json")


def measure(density: float, episodes: int, workers: int, policy=StraightPolicy, name="straight"):
    # the uniform layout: density is what this calibrates (the paper forest's is fixed by its grid)
    cfg = EnvConfig(forest=replace(FORESTS["dense"], density_per_m2=density))
    res = ev.evaluate(policy, episodes, CALIBRATION_SEED, cfg, workers=workers, label=f"{name} @ {density:.4f}")
    return ev.summarize(name, res, CALIBRATION_SEED, cfg)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--start", type=float, default=DEFAULT_DENSITY_PER_M2)
    ap.add_argument("--tolerance", type=float, default=0.015)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    if args.episodes < 500:
        print("note: SPEC §1 asks for >= 500 episodes for the recorded calibration", file=sys.stderr)

    t0 = time.time()
    density, rounds = args.start, []
    for _ in range(args.rounds):
        s = measure(density, args.episodes, args.workers)
        s12 = s["collision_free"]["12"]
        rounds.append({"density_per_m2": density, "S_12m": s12, "avoidance_rate": s["avoidance_rate"]})
        print(f"density {density:.5f}/m²: S(12 m) = {s12:.3f}, straight avoidance {100 * s['avoidance_rate']:.1f} %")
        if abs(s12 - TARGET_S12) <= args.tolerance:
            break
        density *= math.log(TARGET_S12) / math.log(max(min(s12, 0.999), 1e-3))
        density = round(density, 4)
    straight = s
    rnd = measure(density, args.episodes, args.workers, RandomPolicy, "random")
    print(ev.format_table([straight, rnd]))
    record = {
        "density_per_m2": density,
        "target": "Kaplan-Meier collision-free probability of straight-line flight at 12 m = 0.20 (paper Fig. 8)",
        "episodes": args.episodes,
        "seed": CALIBRATION_SEED,
        "rounds": rounds,
        "straight": {k: straight[k] for k in ("obstacles_encountered", "crashes", "avoidance_rate", "mean_distance_m")}
        | {"S_12m": straight["collision_free"]["12"], "S_25m": straight["collision_free"]["25"]},
        "random": {k: rnd[k] for k in ("obstacles_encountered", "crashes", "avoidance_rate", "mean_distance_m")}
        | {"S_12m": rnd["collision_free"]["12"], "S_25m": rnd["collision_free"]["25"]},
        "paper": {"straight_avoidance": 0.47, "random_avoidance": 0.62},
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}",
        "wall_s": round(time.time() - t0, 1),
    }
    if not args.no_write:
        with open(OUT, "w") as f:
            json.dump(record, f, indent=1)
        print(f"wrote {os.path.normpath(OUT)}")
    print(f"calibrated density: {density} cylinders/m² (set DEFAULT_DENSITY_PER_M2 to it)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
