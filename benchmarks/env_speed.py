"""Env step speed against the cost of the render it cannot avoid (issue 2's targets).

Prints, in one run on one process:
* env steps/s: physics (24 ticks of the 240 Hz controller), camera, laser, reward,
  metrics and frame stack, random policy, resets included;
* the time of one bare 84x84 TinyRenderer call on the same scenes (the env's own culled
  scene at sampled steps, rendered again with nothing else around it);
* their ratio (target: an env step costs <= 1.5 bare renders) and peak memory;
* for scale, a bare render with every cylinder within camera range in the scene;
* with ``--looks plain randomized unseen``: the same run in each look one after another (one
  process, the same forest seeds and actions), and each look's env steps/s against plain's
  (issue 26's cost: goal at least 0.8 of plain).

    python benchmarks/env_speed.py [--steps 3000] [--looks plain randomized unseen]
"""
from __future__ import annotations

import argparse
import resource
import statistics
import time

import numpy as np

from deepflight.sim.camera import look_at
from deepflight.cli.options import add_forest_option
from deepflight.common.looks import LOOKS
from deepflight.sim.config import forest_config
from deepflight.sim.env import ForestEnv
from deepflight.sim.world import ForestWorld


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    add_forest_option(ap)
    ap.add_argument("--looks", nargs="+", choices=LOOKS, default=["plain"],
                    help="the looks to time, one after another in this process (default: plain)")
    args = ap.parse_args()
    rates = {}
    for looks in args.looks:
        print(f"-- looks {looks!r}")
        rates[looks] = run(args, looks)
    if len(rates) > 1 and "plain" in rates:
        for looks, rate in rates.items():
            print(f"looks {looks!r}: {rate:.0f} env steps/s, {rate / rates['plain']:.2f} of plain"
                  + ("   [goal >= 0.8]" if looks != "plain" else ""))


def run(args, looks: str) -> float:
    env = ForestEnv(forest=forest_config(args.forest), looks=looks)
    rng = np.random.default_rng(args.seed)
    seed = args.seed
    env.reset(seed=seed)
    for _ in range(50):  # warm-up
        *_, term, trunc, _ = env.step(4)
        if term or trunc:
            seed += 1
            env.reset(seed=seed)

    step_s, bare_s, visible, resets = [], [], [], 0
    cam = env.world.camera
    t_all = time.perf_counter()
    for i in range(args.steps):
        t0 = time.perf_counter()
        *_, term, trunc, _ = env.step(int(rng.integers(9)))
        step_s.append(time.perf_counter() - t0)
        if i % 10 == 0:  # the same scene, rendered bare
            s = env.world.state()
            lens, fwd = look_at(s.x, s.y, s.z, s.yaw, env.config.camera)
            t0 = time.perf_counter()
            cam.render_bare(lens, fwd)
            bare_s.append(time.perf_counter() - t0)
            visible.append(cam.visible_count)
        if term or trunc:  # seeded resets: every look flies the same forests
            seed += 1
            env.reset(seed=seed)
            resets += 1
    wall = time.perf_counter() - t_all - sum(bare_s)
    steps_per_s = args.steps / wall
    mean_step = statistics.mean(step_s)
    mean_bare = statistics.mean(bare_s)

    # For scale: the same kind of view with every cylinder within camera range in the scene.
    full = ForestWorld(full_scene=True)
    full.reset(env.forest, 0, 0, 2.0, 0.0)
    s = env.world.state()
    full.quad.reset(s.x, s.y, s.z, s.yaw)
    fs = full.state()
    full.render(fs)
    lens, fwd = look_at(fs.x, fs.y, fs.z, fs.yaw, full.camera_cfg)
    t0 = time.perf_counter()
    for _ in range(50):
        full.camera.render_bare(lens, fwd)
    full_bare = (time.perf_counter() - t0) / 50
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    print(f"forest {env.config.forest.name!r}: {len(env.forest)} cylinders; in the render scene: mean {statistics.mean(visible):.1f}, "
          f"max {max(visible)}")
    print(f"env steps/s (one process, resets included): {steps_per_s:.0f}   [target >= 500]")
    print(f"env step: mean {1e3 * mean_step:.2f} ms, p50 {1e3 * statistics.median(step_s):.2f} ms, "
          f"p99 {1e3 * np.percentile(step_s, 99):.2f} ms  ({resets} resets)")
    print(f"bare 84x84 render of the same scenes: mean {1e3 * mean_bare:.2f} ms")
    print(f"ratio env step / bare render: {mean_step / mean_bare:.2f}   [target <= 1.5]")
    print(f"bare render with all {full.camera.visible_count} cylinders in camera range in the scene: "
          f"{1e3 * full_bare:.2f} ms")
    print(f"peak memory (RSS): {peak_mb:.0f} MB")
    env.close()
    full.close()
    return steps_per_s


if __name__ == "__main__":
    main()
