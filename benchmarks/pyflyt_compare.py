"""Our env against PyFlyt's QuadX with an 84x84 camera at 10 Hz, side by side in one run
(issue 31 part 3: keep ours at least 10x PyFlyt's).

One process steps, in rounds (so that a change in the machine's load reaches every row
alike): ``ForestEnv`` (``deepflight/Forest-v0``) in every look (plain, randomized, unseen)
with every sensor (rgb, depth, laser), and PyFlyt's ``QuadXHoverEnv`` with its drone camera
switched on at 84x84. Both take one step as 0.1 s of flight: 24 ticks of 240 Hz physics
under a velocity / yaw-rate controller and one camera frame, a random yaw rate of our nine
each step. It prints each env's steps/s over its ``step`` calls, its mean reset time, and
its step rate over PyFlyt's.

PyFlyt is not a dependency of this project: the script runs in an environment of its own,
with PyFlyt and this project installed (no --system-site-packages):

    python3 -m venv /tmp/pyflyt-venv
    /tmp/pyflyt-venv/bin/pip install -c constraints.txt PyFlyt -e .
    /tmp/pyflyt-venv/bin/python benchmarks/pyflyt_compare.py [--steps 1500] [--rounds 3]

(on a CPU-only machine, install torch's CPU build first, as the README's install says).

PyFlyt's camera, as read in PyFlyt 0.29.0's installed sources: ``QuadXBaseEnv.begin_reset``
(``PyFlyt/gym_envs/quadx_envs/quadx_base_env.py`` lines 179-183) turns the drone camera on
when ``drone_options["use_camera"]`` or a render mode is set and sets ``camera_fps`` to
``120 / env_step_ratio``, the agent's rate; ``QuadXHoverEnv.reset``
(``quadx_hover_env.py`` lines 80-81) passes no drone options, so the camera's resolution is
``QuadX``'s default 128x128 (``PyFlyt/core/drones/quadx.py`` lines 32-38: no gimbal, 20°
up-tilt, 90° field of view) unless ``begin_reset`` is given ``camera_resolution``, which
the subclass below does; ``quadx.py`` lines 213-220 capture every ``physics_hz / camera_fps``
= 240 / 10 = 24 physics steps and lines 544-545 capture in ``update_last``, one
``getCameraImage`` (RGBA, depth and segmentation: ``PyFlyt/core/abstractions/camera.py``
line 166). ``agent_hz=10``: one env step is 12 aviary steps of 2 physics steps at 240 Hz.
Flight mode 4 (u, v, yaw rate, z) flies 1 m/s forward at 1 m holding a yaw rate, as ours
does; the hover env's world is the ground plane alone, where ours has its forest.
"""
from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from importlib import metadata

import numpy as np

from deepflight.common.looks import LOOKS
from deepflight.common.sensors import SENSORS
from deepflight.sim.env import ForestEnv

YAW_RATES = [0.2 * (a - 4) for a in range(9)]  # SPEC §1's actions, for both envs

INSTALL = ("PyFlyt is not installed in this environment. It is not a dependency of deepflight: make it an "
           "environment of its own:\n  python3 -m venv /tmp/pyflyt-venv\n"
           "  /tmp/pyflyt-venv/bin/pip install -c constraints.txt PyFlyt -e .\n"
           "  /tmp/pyflyt-venv/bin/python benchmarks/pyflyt_compare.py")


class Row:
    """One env under test: its steps, their time, its resets."""

    def __init__(self, name: str, env, act):
        self.name, self.env, self.act = name, env, act
        self.seed = 0
        self.step_s, self.steps, self.reset_s, self.resets = 0.0, 0, 0.0, 0

    def reset(self) -> None:
        t0 = time.perf_counter()
        self.env.reset(seed=self.seed)
        self.reset_s += time.perf_counter() - t0
        self.resets += 1
        self.seed += 1

    def run(self, steps: int, rng) -> None:
        for _ in range(steps):
            a = int(rng.integers(9))
            t0 = time.perf_counter()
            *_, terminated, truncated, _ = self.env.step(self.act(a))
            self.step_s += time.perf_counter() - t0
            self.steps += 1
            if terminated or truncated:
                self.reset()


def pyflyt_row():
    from PyFlyt.gym_envs.quadx_envs.quadx_hover_env import QuadXHoverEnv

    class QuadXCamera(QuadXHoverEnv):
        """QuadX-Hover with the drone camera on at 84x84 (its reset passes no drone options)."""

        def reset(self, *, seed=None, options=None):
            self.begin_reset(seed, options, drone_options={"use_camera": True, "camera_resolution": (84, 84)})
            self.end_reset(seed, options)
            return self.state, self.info

    env = QuadXCamera(flight_mode=4, agent_hz=10, max_duration_seconds=100.0, flight_dome_size=np.inf)
    return Row("PyFlyt QuadX, 84x84 camera", env, lambda a: np.array([1.0, 0.0, YAW_RATES[a], 1.0]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=1500, help="steps of each env, over all rounds")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if importlib.util.find_spec("PyFlyt") is None:
        print(INSTALL, file=sys.stderr)
        return 2
    import pybullet

    rows = [pyflyt_row()] + [Row(f"ours, {looks}, {sensor}", ForestEnv(looks=looks, sensor=sensor), lambda a: a)
                             for looks in LOOKS for sensor in SENSORS]
    print(f"PyFlyt {metadata.version('PyFlyt')}, pybullet {metadata.version('pybullet')} (API {pybullet.getAPIVersion()}), "
          f"numpy {np.__version__}, python {sys.version.split()[0]}; {args.steps} steps each in {args.rounds} rounds")
    rng = np.random.default_rng(args.seed)
    for row in rows:
        row.reset()
        row.run(20, rng)  # warm-up: first frames, caches
        row.step_s, row.steps, row.reset_s, row.resets = 0.0, 0, 0.0, 0
    per_round = -(-args.steps // args.rounds)
    for _ in range(args.rounds):
        for row in rows:
            row.run(per_round, rng)
    base = rows[0].steps / rows[0].step_s
    print(f"{'env':<30}{'steps/s':>9}{'ms/step':>9}{'resets':>8}{'ms/reset':>10}{'x PyFlyt':>10}")
    for row in rows:
        rate = row.steps / row.step_s
        reset_ms = f"{1e3 * row.reset_s / row.resets:.0f}" if row.resets else "-"
        print(f"{row.name:<30}{rate:>9.0f}{1e3 / rate:>9.2f}{row.resets:>8}{reset_ms:>10}{rate / base:>10.1f}")
    for row in rows:
        row.env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
