"""How many full-stack pairs one machine holds in real time without lag, on Ray (issue 15).

For each ``--speeds`` factor F and N = 1, 2, ...: flies N real-time episodes at once the way
``deepflight sitl-eval --ray --parallel N --speed F`` does (each a Ray task: a vehicle process,
a runner process and the harness watching them), each ``--seconds`` of vehicle time under the
policy, and counts the ``lag`` records in the vehicles' logs (a vehicle that fell more than
0.25 s behind its schedule). It stops a factor at the first N with lag, or at ``--max-pairs``.
The local Ray gets --max-pairs logical CPUs, so Ray's scheduler places all N at once and the machine's
cores are what is measured. The forests are evaluation seeds 1 000 034 on, which the shipped
model flies for 53-100 s in process (``models/eval.json``), so few flights end early.

Prints, per round: N, pairs that lagged, lag records, the lowest speed any vehicle held,
episodes that ended in a crash, wall time; and the load average before the round (other jobs
on the machine count against the pairs).

    python benchmarks/sitl_pairs.py [--speeds 1 3] [--min-pairs 1] [--max-pairs 8] [--seconds 30]
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time


FIRST_SEED = 1000034  # forests 1 000 034-044: the shipped model flies 53-100 s in each, in process


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", type=float, nargs="+", default=[1.0, 3.0])
    ap.add_argument("--max-pairs", type=int, default=8)
    ap.add_argument("--min-pairs", type=int, default=1, help="the first N tried")
    ap.add_argument("--seconds", type=float, default=30.0, help="vehicle seconds under the policy per episode")
    ap.add_argument("--model", default="models/dqn.ts")
    args = ap.parse_args()

    from deepflight.scale.cluster import LOCAL, ray_session
    from deepflight.scale.sitl import fly_on_ray
    from deepflight.sim.config import EnvConfig

    work = tempfile.mkdtemp(prefix="sitl-pairs-")
    held = {}
    with ray_session(LOCAL, num_cpus=args.max_pairs):  # room for every pair: each reserves at most 1
        for speed in args.speeds:
            print(f"speed {speed:g}x, {args.seconds:g} s of vehicle time per episode, {os.cpu_count()} cores")
            print(f"{'pairs':>5} {'lagged':>6} {'lag records':>11} {'lowest held':>11} {'crashes':>7} "
                  f"{'wall s':>7} {'load before':>11}")
            for n in range(args.min_pairs, args.max_pairs + 1):
                load = os.getloadavg()[0]
                t0 = time.monotonic()
                lagged = records = crashes = 0
                lowest = speed
                for o in fly_on_ray(n, FIRST_SEED, os.path.join(work, f"x{speed:g}_n{n}"), args.model, parallel=n,
                                    env_config=EnvConfig(), speed=speed, max_s=args.seconds):
                    log = [json.loads(line) for line in open(os.path.join(o.workdir, "vehicle.jsonl"))]
                    lags = [r for r in log if r["type"] == "lag"]
                    lagged += bool(lags)
                    records += len(lags)
                    lowest = min([lowest] + [r["held_speed"] for r in lags])
                    crashes += bool(o.result is not None and o.result.crashed)
                print(f"{n:>5} {lagged:>6} {records:>11} {lowest:>10.2f}x {crashes:>7} "
                      f"{time.monotonic() - t0:>7.1f} {load:>11.2f}", flush=True)
                if lagged:
                    break
                held[speed] = n
    print("held without lag: " + ", ".join(f"{n} pairs at {s:g}x" for s, n in held.items()))


if __name__ == "__main__":
    main()
