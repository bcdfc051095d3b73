"""How fast ``deepflight replay`` renders, and what ``fly --record-frames`` costs the runner (issue 14).

1. Replay: flies one lockstep full-stack episode of the shipped model (``sitl --lockstep
   --in-flight`` + ``fly --record-frames``, as the replay test does), then times reading its
   logs, drawing every frame (video frames per second, drawing alone) and writing the MP4
   (drawing and encoding), and prints the rate against the 10 Hz of vehicle time each
   frame stands for.
2. Recording: the runner's frame-capture-to-setpoint latency (``benchmarks/runner_latency.py``'s
   stand-in autopilot and 30 Hz camera on loopback, float32 TorchScript) with and without
   ``--record-frames``, the flights taken in turn (``--rounds``) so a load that comes and goes
   falls on both; and the recorder's own cost a frame (``FrameRecorder.write``, 84 x 84).

    python benchmarks/replay_speed.py [--seconds 20] [--rounds 2] [--seed 1000000]
"""
import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from runner_latency import run_backend  # noqa: E402

from deepflight.common.seeds import EVAL_SEED_BASE  # noqa: E402


def replay_rate(model, seed, workdir):
    from deepflight.ground.flightlog import load_flight
    from deepflight.ground.replay import FlightRenderer, write_video
    from deepflight.harness.sitl_eval import fly_episode, scene_for_seed
    from deepflight.sim.config import EnvConfig
    from deepflight.sim.env import ForestEnv

    env = ForestEnv(EnvConfig())
    forest, start = scene_for_seed(env, seed)
    env.close()
    run = fly_episode(model, forest, start, os.path.join(workdir, "flight"), lockstep=(seed, "paper"),
                      record_frames=os.path.join(workdir, "flight", "frames"))
    t0 = time.perf_counter()
    renderer = FlightRenderer(load_flight([run.vehicle_log, run.runner_log]))
    load_s = time.perf_counter() - t0
    times = renderer.times()
    t0 = time.perf_counter()
    for t in times:
        renderer.frame(float(t))
    draw_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    n = write_video(renderer, os.path.join(workdir, "flight.mp4"), progress=False)
    video_s = time.perf_counter() - t0
    return {"frames": n, "vehicle_s": float(times[-1] - times[0]), "load_s": load_s, "draw_fps": n / draw_s,
            "video_fps": n / video_s, "mp4_bytes": os.path.getsize(os.path.join(workdir, "flight.mp4"))}


def recorder_cost_us(workdir, n=5000):
    from deepflight.onboard.frame_record import FrameRecorder

    frames = np.random.default_rng(0).integers(0, 256, (16, 84, 84), dtype=np.uint8)
    rec = FrameRecorder(os.path.join(workdir, "cost"))
    costs = []
    for i in range(n):
        t0 = time.perf_counter()
        rec.write(frames[i % len(frames)])
        costs.append(time.perf_counter() - t0)
    rec.close()
    us = np.array(costs) * 1e6
    return float(np.percentile(us, 50)), float(np.percentile(us, 99))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="models/dqn.ts")
    p.add_argument("--seed", type=int, default=EVAL_SEED_BASE, help="the replayed flight's forest")
    p.add_argument("--seconds", type=float, default=20.0, help="each runner flight (default 20)")
    p.add_argument("--rounds", type=int, default=2, help="runner flights per setting, taken in turn (default 2)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        r = replay_rate(args.model, args.seed, tmp)
        print("replay: %d frames (%.1f s of vehicle time) of forest %d, logs read in %.2f s; drawing %.0f frames/s, "
              "drawing + MP4 %.0f frames/s = %.1fx real time; %.0f kB of video"
              % (r["frames"], r["vehicle_s"], args.seed, r["load_s"], r["draw_fps"], r["video_fps"],
                 r["video_fps"] / 10.0, r["mp4_bytes"] / 1e3))
        p50, p99 = recorder_cost_us(tmp)
        print("recorder: FrameRecorder.write of an 84x84 frame p50 %.1f us, p99 %.1f us" % (p50, p99))
        rows = {"off": [], "on": []}
        for k in range(args.rounds):
            for setting in ("off", "on"):
                extra = ["--record-frames", os.path.join(tmp, "rec%d" % k)] if setting == "on" else []
                rows[setting].append(run_backend(args.model, "ts", args.seconds, tmp, extra, "%s%d" % (setting, k)))
        print("runner on loopback, float32 TorchScript, camera 30 Hz, %d x %.0f s per setting, %d CPUs"
              % (args.rounds, args.seconds, os.cpu_count()))
        print("%-22s%10s%10s%11s%14s%11s" % ("--record-frames", "p50 ms", "p99 ms", "decisions", "setpoints Hz",
                                             "CPU share"))
        for setting, flights in rows.items():
            print("%-22s%10.2f%10.2f%11d%14.1f%10.1f%%" % (
                setting, np.median([f["latency_ms_p50"] for f in flights]),
                np.median([f["latency_ms_p99"] for f in flights]), sum(f["decisions"] for f in flights),
                np.mean([f["setpoint_hz"] for f in flights]), 100 * np.mean([f["cpu_share"] for f in flights])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
