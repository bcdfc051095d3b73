"""A long flight (issue 30, part 4): the full stack in real time for half an hour of flight.

One vehicle (``sitl --in-flight --episodes-from-stdin --speed F``) and one runner (``fly``)
fly the evaluation forests back to back, an episode ending at a collision or after 100 s, the
next one starting at once on the same processes (``harness/sitl_eval.py`` ``EpisodePair``).
Every minute of wall time it prints the vehicle's and the runner's resident memory (VmRSS),
the runner's decision rate and latency percentiles over that minute (frame in hand to
setpoint written, its log's ``latency_ms``), the episodes flown and the vehicle's ``lag``
records so far (a minute where the vehicle could not hold F). At the end: memory growth from
the first sample to the last, and the p99 latency of the first and the last minutes.

Targets (issue 30): memory growth under 5 MB, no lag record at 1x on an idle machine, p99 flat.

    python benchmarks/soak.py [--minutes 30] [--speed 1] [--model models/dqn.ts]
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import tempfile
import threading
import time

import numpy as np

from deepflight.common.seeds import EVAL_SEED_BASE


def rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except FileNotFoundError:  # it exited: the row says so, the flight thread says why
        pass
    return float("nan")


class LogTail:
    """The JSON lines appended to a file since the last call."""

    def __init__(self, path: str):
        self.path, self.offset = path, 0

    def new(self) -> list:
        if not os.path.exists(self.path):
            return []
        with open(self.path) as f:
            f.seek(self.offset)
            data = f.read()
        done = data.rfind("\n") + 1
        self.offset += done
        return [json.loads(line) for line in data[:done].splitlines() if line]


def lag_records(workdir: str) -> int:
    n = 0
    for path in glob.glob(os.path.join(workdir, "vehicle-*.jsonl")):
        with open(path) as f:
            n += sum('"type":"lag"' in line for line in f)
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="minutes of flight (default 30)")
    ap.add_argument("--speed", type=float, default=1.0, help="the vehicle's real-time factor (default 1)")
    ap.add_argument("--model", default="models/dqn.ts")
    ap.add_argument("--seed", type=int, default=EVAL_SEED_BASE)
    ap.add_argument("--sample-s", type=float, default=60.0, help="wall seconds between rows (default 60)")
    args = ap.parse_args()

    from deepflight.harness.sitl_eval import EpisodePair
    from deepflight.sim.config import EnvConfig

    work = tempfile.mkdtemp(prefix="soak-")
    pair = EpisodePair(args.model, EnvConfig(), work, max_s=100.0, speed=args.speed)
    flown = {"episodes": 0, "sim_s": 0.0, "ended": []}
    stop = threading.Event()

    def fly():
        seed = args.seed
        while not stop.is_set():
            run = pair.fly(seed)
            if stop.is_set():  # the soak's end stopped this episode's processes
                return
            if run.ended not in ("collision", "time limit"):
                flown["ended"].append(f"seed {seed}: {run.ended}")
                stop.set()
                return
            with open(run.vehicle_log) as f:
                states = [json.loads(line) for line in f if '"type":"state"' in line]
            flown["episodes"] += 1
            flown["sim_s"] += states[-1]["t_s"] - states[0]["t_s"] if states else 0.0
            seed += 1

    flier = threading.Thread(target=fly, daemon=True)
    flier.start()
    runner_log = LogTail(pair.runner_log)
    rows = []
    t0 = time.monotonic()
    print(f"soak: {args.minutes:g} min of flight at {args.speed:g}x, logs in {work}")
    print(f"{'min':>5} {'episodes':>8} {'flown s':>8} {'vehicle MB':>10} {'runner MB':>9} {'decisions/s':>11} "
          f"{'p50 ms':>7} {'p99 ms':>7} {'lag':>4}", flush=True)
    try:
        while not stop.is_set() and flown["sim_s"] < args.minutes * 60.0:
            stop.wait(args.sample_s)
            if pair.vehicle is None or pair.runner is None:
                continue
            lat = [r["latency_ms"] for r in runner_log.new() if r["type"] == "decision"]
            row = {"minute": (time.monotonic() - t0) / 60.0, "episodes": flown["episodes"], "sim_s": flown["sim_s"],
                   "vehicle_mb": rss_mb(pair.vehicle.pid), "runner_mb": rss_mb(pair.runner.pid),
                   "rate": len(lat) / args.sample_s, "p50": float(np.percentile(lat, 50)) if lat else float("nan"),
                   "p99": float(np.percentile(lat, 99)) if lat else float("nan"), "lag": lag_records(work)}
            rows.append(row)
            print(f"{row['minute']:>5.1f} {row['episodes']:>8d} {row['sim_s']:>8.0f} {row['vehicle_mb']:>10.1f} "
                  f"{row['runner_mb']:>9.1f} {row['rate']:>11.2f} {row['p50']:>7.2f} {row['p99']:>7.2f} "
                  f"{row['lag']:>4d}", flush=True)
    finally:
        stop.set()
        pair.close()
    if flown["ended"]:
        print("an episode did not end as an episode does: " + "; ".join(flown["ended"]))
    if len(rows) >= 2:
        first, last = rows[0], rows[-1]
        print(f"\n{flown['episodes']} episodes, {flown['sim_s'] / 60:.1f} min of flight in "
              f"{(time.monotonic() - t0) / 60:.1f} min: memory growth vehicle {last['vehicle_mb'] - first['vehicle_mb']:+.1f} "
              f"MB, runner {last['runner_mb'] - first['runner_mb']:+.1f} MB (first to last minute); p99 latency "
              f"{first['p99']:.2f} ms in the first minute, {last['p99']:.2f} ms in the last; {last['lag']} lag record(s)")


if __name__ == "__main__":
    main()
