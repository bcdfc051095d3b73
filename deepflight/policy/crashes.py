"""Why a policy crashed: the anatomy of each collision, and whether it could still be avoided.

For every crash of a flown episode it records where the cylinder that was hit lay (bearing
from the heading at the crash: 0° dead ahead, +90° abeam on the left), how many steps
before the crash the camera last had it in its field of view (0: in the last frame; up to
3: still in the 4-frame observation), and whether the privileged planner
(:mod:`deepflight.sim.expert`), given control ``k`` steps before the crash, flies on
without one — with the whole map, and with only what the camera saw in the last 4 frames.
The earliest ``k`` from which the camera-limited planner no longer helps is the point of
no return: when it is a fraction of a second, the policy's fatal choice was a late one,
made with the cylinder in view.

An episode is re-flown from its recorded actions (the simulator is deterministic), so the
policy runs once per episode and each look-back costs only simulator steps.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from deepflight.common.angles import wrap_pi
from deepflight.sim.expert import PrivilegedPlanner

LOOKBACK_STEPS = (3, 6, 10, 15, 20, 30)  # policy steps of 0.1 s
RESCUE_STEPS = 60  # a rescue flies this long after taking over without a crash
FRAME_STACK = 4


@dataclass(frozen=True)
class Crash:
    seed: int
    step: int  # the crash step (1-based: the episode's length)
    obstacles_encountered: int
    bearing_deg: float  # of the hit cylinder's centre from the heading at the crash, + left
    last_seen_steps_ago: int | None  # None: never in view this episode
    last_actions: list  # the policy's last 20 actions
    rescued: dict = field(default_factory=dict)  # planner name -> {k: bool}


def fly(env, policy, seed: int, options: dict | None = None) -> tuple:
    """(actions, last info) of one episode of ``policy`` in ``env`` (a ForestEnv)."""
    obs, _ = env.reset(seed=seed, options=options)
    if getattr(policy, "needs_env", False):
        policy.attach(env.unwrapped)
    policy.reset(seed)
    actions = []
    while True:
        a = int(policy.act(obs))
        actions.append(a)
        obs, _, terminated, truncated, info = env.step(a)
        if terminated or truncated:
            return actions, info


def _refly(env, seed: int, options, actions) -> None:
    env.reset(seed=seed, options=options)
    for a in actions:
        env.step(a)


def _rescued(env, seed: int, options, actions: list, planner: PrivilegedPlanner, steps: int) -> bool:
    """Whether ``planner``, flying after ``actions``, goes ``steps`` steps (or to the episode's
    end) without a crash."""
    _refly(env, seed, options, actions)
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(planner.act_in(env))
        if terminated or truncated:
            return not info["crashed"]
    return True


def anatomy(env, seed: int, actions: list, obstacles_encountered: int, options: dict | None = None,
            lookbacks=LOOKBACK_STEPS, planners: dict | None = None, rescue_steps: int = RESCUE_STEPS) -> Crash:
    """The anatomy of the crash that ends the episode flown by ``actions``."""
    config = env.unwrapped.config
    planners = planners or {"map": PrivilegedPlanner(config),
                            "camera": PrivilegedPlanner(config, seen_frames=FRAME_STACK)}
    _refly(env, seed, options, actions)
    u = env.unwrapped
    s, forest = u.world.state(), u.forest
    hit = int(np.argmin(forest.surface_distance(s.x, s.y)))
    bearing = math.degrees(wrap_pi(math.atan2(forest.y[hit] - s.y, forest.x[hit] - s.x) - s.yaw))
    poses = list(u.trajectory)
    seer = next(iter(planners.values()))
    last_seen = next((len(poses) - 1 - i for i in range(len(poses) - 1, -1, -1)
                      if hit in seer.seen(forest, [poses[i]])), None)
    rescued = {name: {k: _rescued(env, seed, options, actions[:len(actions) - k], planner, rescue_steps)
                      for k in lookbacks if k <= len(actions)}
               for name, planner in planners.items()}
    return Crash(seed, len(actions), obstacles_encountered, round(bearing, 1), last_seen, actions[-20:], rescued)


def command_stats(flights: list, config) -> dict:
    """How the policy moves the yaw-rate command over ``flights`` (each a list of actions; every
    episode starts flying straight): the mean change from one step to the next, the share of
    straight-flight commands, and reversals (a left turn after a right one, or the reverse,
    straight flight in between not counted) per second."""
    straight = config.n_actions // 2
    changes, reversals, steps, straights = [], 0, 0, 0
    for actions in flights:
        rates = [config.yaw_rate_of(a) for a in [straight, *actions]]
        changes += [abs(b - a) for a, b in zip(rates, rates[1:])]
        sides = [a > straight for a in actions if a != straight]
        reversals += sum(a != b for a, b in zip(sides, sides[1:]))
        steps += len(actions)
        straights += sum(a == straight for a in actions)
    steps = max(steps, 1)
    return {"mean_yaw_rate_change_rad_s": float(np.mean(changes)) if changes else 0.0,
            "straight_share": straights / steps, "reversals_per_s": reversals * config.policy_hz / steps}


def summarize(crashes: list, episodes: int, lookbacks=LOOKBACK_STEPS, commands: dict | None = None) -> dict:
    """Shares over the crashes: rescued per planner and look-back, where the cylinders lay;
    ``commands``: :func:`command_stats` of all the episodes."""
    out = {"episodes": episodes, "crashes": len(crashes), "rescued_share": {}}
    if commands is not None:
        out["commands"] = commands
    for name in (crashes[0].rescued if crashes else {}):
        out["rescued_share"][name] = {
            k: float(np.mean([c.rescued[name][k] for c in crashes if k in c.rescued[name]]))
            for k in lookbacks if any(k in c.rescued[name] for c in crashes)}
    if crashes:
        seen = [c.last_seen_steps_ago for c in crashes]
        out["median_abs_bearing_deg"] = float(np.median([abs(c.bearing_deg) for c in crashes]))
        out["in_observation_share"] = float(np.mean([a is not None and a < FRAME_STACK for a in seen]))
        out["first_obstacle_share"] = float(np.mean([c.obstacles_encountered <= 1 for c in crashes]))
    out["detail"] = [asdict(c) for c in crashes]
    return out


def format_summary(summary: dict) -> str:
    lines = [f"{summary['crashes']} crashes in {summary['episodes']} episodes"]
    if "commands" in summary:
        c = summary["commands"]
        lines.append(f"  yaw-rate command: changes by {c['mean_yaw_rate_change_rad_s']:.2f} rad/s a step on average, "
                     f"straight in {100 * c['straight_share']:.0f} % of steps, "
                     f"{c['reversals_per_s']:.1f} left/right reversals a second")
    for name, shares in summary["rescued_share"].items():
        row = "  ".join(f"{k / 10:.1f} s: {100 * v:3.0f} %" for k, v in shares.items())
        lines.append(f"  planner ({name}) takes over before the crash and avoids it:  {row}")
    if summary["crashes"]:
        lines.append(f"  hit cylinder: median |bearing| {summary['median_abs_bearing_deg']:.0f}° from the heading; "
                     f"still in the observation (last {FRAME_STACK} frames) in "
                     f"{100 * summary['in_observation_share']:.0f} %; at the episode's first obstacle in "
                     f"{100 * summary['first_obstacle_share']:.0f} %")
    return "\n".join(lines)
