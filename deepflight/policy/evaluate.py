"""Evaluation in the form of the paper: Table I (encounters, crashes, avoidance rate) and
Fig. 8 (Kaplan–Meier collision-free probability against distance flown).

Episode ``i`` of an evaluation with seed ``S`` runs the forest of seed ``S + i``, so an
evaluation is reproducible and two policies evaluated with the same seed fly the same
forests from the same starts.

With the goal task (``EnvConfig.goal``, SPEC §1) every episode is a mission, and the summary
gets a ``mission`` block: reached without a collision, collided, timed out, the mean time of
the missions reached and their mean path length over the straight line (start to the
arrival circle: the goal's distance less the arrival radius, so a straight flight scores
1.00) — :func:`mission_summary`, :func:`format_mission_table`.
"""
from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field

import numpy as np

from deepflight.policy import paper
from deepflight.sim.config import EnvConfig
from deepflight.sim.metrics import avoidance_rate, kaplan_meier

DISTANCES_M = list(range(1, 101))  # the collision-free curve is reported every metre
_PLOT_MARGIN_M = 8.0


@dataclass
class EpisodeResult:
    seed: int
    steps: int
    distance_m: float
    crashed: bool
    obstacles_encountered: int
    episode_return: float
    displacement_m: float = 0.0  # from the start at the end: far below distance_m means circling
    path: list = field(default_factory=list, repr=False)  # [(x, y), ...] per step
    cylinders: list = field(default_factory=list, repr=False)  # [(x, y, r)] near the path
    look: dict | None = None  # a drawn look's parameters (deepflight.sim.looks.Look.to_json); None: plain
    # with a goal: reached, timed_out, time_s, path_over_straight, straight_m, goal (x, y), goal_distance_m
    # (left at the end); None without (and then not in the JSON)
    mission: dict | None = None


def run_episode(env, policy, seed: int, keep_path: bool = False) -> EpisodeResult:
    """Fly one episode of ``policy`` in ``env`` (a ForestEnv) from the forest of ``seed``."""
    obs, info = env.reset(seed=seed)
    if getattr(policy, "needs_env", False):
        policy.attach(env.unwrapped)
    policy.reset(seed)
    reads_goal = getattr(policy, "reads_goal", False)  # act(obs, info): flies to info's goal
    total, steps = 0.0, 0
    while True:
        obs, r, terminated, truncated, info = env.step(policy.act(obs, info) if reads_goal else policy.act(obs))
        total += r
        steps += 1
        if terminated or truncated:
            break
    return _result(env, seed, keep_path, info, truncated, total, steps)


@dataclass
class _Flight:
    """One episode in the air in :func:`run_episodes`."""
    env: object
    index: int  # in the jobs
    seed: int
    keep_path: bool
    obs: np.ndarray
    info: dict
    total: float = 0.0
    steps: int = 0


def batches(policy) -> bool:
    """Whether ``policy`` decides for several episodes at once (``act_batch``; stateless)."""
    return hasattr(policy, "act_batch")


def run_episodes(envs: list, policy, jobs: list, on_result=None) -> list:
    """Fly ``jobs`` (``(seed, keep_path)`` each) over ``envs`` side by side; the EpisodeResults in
    the order of ``jobs``, each :func:`run_episode`'s for its seed.

    Every step, one ``policy.act_batch`` call decides for every episode in the air (one forward
    pass of a network: :class:`deepflight.policy.model_policy.QPolicy`); an env whose episode
    ends starts the next job. An episode depends on nothing but its seed and its actions, and
    ``act_batch`` returns ``act``'s, so flying side by side changes no result. A policy that
    does not batch flies the jobs one after another in ``envs[0]``. ``on_result(result)`` is
    called as each episode ends.
    """
    if len(envs) == 1 or not batches(policy):
        results = []
        for job in jobs:
            results.append(run_episode(envs[0], policy, *job))
            if on_result is not None:
                on_result(results[-1])
        return results
    results = [None] * len(jobs)
    queue = iter(enumerate(jobs))

    def take_off(env):
        nxt = next(queue, None)
        if nxt is None:
            return None
        i, (seed, keep_path) = nxt
        obs, info = env.reset(seed=seed)
        policy.reset(seed)
        return _Flight(env, i, seed, keep_path, obs, info)

    flights = [f for f in map(take_off, envs) if f is not None]
    while flights:
        actions = policy.act_batch([f.obs for f in flights], [f.info for f in flights])
        airborne = []
        for f, a in zip(flights, actions):
            f.obs, r, terminated, truncated, f.info = f.env.step(a)
            f.total += r
            f.steps += 1
            if terminated or truncated:
                results[f.index] = _result(f.env, f.seed, f.keep_path, f.info, truncated, f.total, f.steps)
                if on_result is not None:
                    on_result(results[f.index])
                f = take_off(f.env)
            if f is not None:
                airborne.append(f)
        flights = airborne
    return results


def _result(env, seed: int, keep_path: bool, info: dict, truncated: bool, total: float, steps: int) -> EpisodeResult:
    """The EpisodeResult of the episode ``env`` has just ended."""
    mission = _mission(env.unwrapped, info, truncated) if "goal_distance_m" in info else None
    path, cylinders = [], []
    if keep_path:
        path = [(x, y) for x, y, _ in env.unwrapped.trajectory]
        xy = np.asarray(path + ([tuple(mission["goal"])] if mission else []))
        lo, hi = xy.min(axis=0) - _PLOT_MARGIN_M, xy.max(axis=0) + _PLOT_MARGIN_M
        f = env.unwrapped.forest
        sel = (f.x > lo[0]) & (f.x < hi[0]) & (f.y > lo[1]) & (f.y < hi[1])
        cylinders = list(zip(f.x[sel].tolist(), f.y[sel].tolist(), f.radius[sel].tolist()))
    look = env.unwrapped.look
    return EpisodeResult(seed, steps, float(info["distance_m"]), bool(info["crashed"]),
                         int(info["obstacles_encountered"]), float(total), float(info["displacement_m"]), path,
                         cylinders, None if look.plain else look.to_json(), mission)


def _mission(env, info: dict, truncated: bool) -> dict:
    """One mission's record from the env at the episode's end."""
    x0, y0, _ = env.trajectory[0]
    gx, gy = info["goal"]
    straight_m = float(np.hypot(gx - x0, gy - y0))
    line_m = straight_m - env.config.goal.arrival_radius_m  # to the arrival circle
    return {"reached": bool(info["reached"]), "timed_out": bool(truncated), "time_s": float(info["t_s"]),
            "path_over_straight": float(info["distance_m"]) / line_m, "straight_m": straight_m,
            "goal": [float(gx), float(gy)], "goal_distance_m": float(info["goal_distance_m"])}


def summarize(policy_name: str, results: list, seed: int, config: EnvConfig | None = None) -> dict:
    """The evaluation JSON: Table I row, Kaplan–Meier curve, and every episode."""
    config = config or EnvConfig()
    crashes = sum(r.crashed for r in results)
    encountered = sum(r.obstacles_encountered for r in results)
    km = kaplan_meier([r.distance_m for r in results], [r.crashed for r in results], DISTANCES_M)
    path_m = sum(r.distance_m for r in results)
    summary = {
        "policy": policy_name,
        "episodes": len(results),
        "seed": seed,
        "obstacles_encountered": encountered,
        "crashes": crashes,
        "avoidance_rate": avoidance_rate(crashes, encountered),
        "mean_distance_m": float(np.mean([r.distance_m for r in results])) if results else 0.0,
        # Net distance from the start over path length. A policy that circles in a clearing
        # never crashes and scores a perfect avoidance rate; this ratio (near 0) gives it away.
        "net_over_path": float(sum(r.displacement_m for r in results) / path_m) if path_m > 0 else 0.0,
        "mean_return": float(np.mean([r.episode_return for r in results])) if results else 0.0,
        "collision_free": {str(k): v for k, v in km.items()},
        "forest": config.forest.name,
        "layout": config.forest.layout,
        "density_per_m2": config.forest.mean_density_per_m2,
        "looks": config.looks,  # each episode's drawn look is in episodes_detail (SPEC §1)
        "sensor": config.sensor,
        "paper": _paper_row(policy_name),
        "episodes_detail": [{k: v for k, v in asdict(r).items()
                             if k not in ("path", "cylinders") and not (k == "mission" and v is None)}
                            for r in results],
    }
    if config.goal is not None:
        summary["mission"] = mission_summary(results, config)
    return summary


def mission_summary(results: list, config: EnvConfig) -> dict:
    """The mission table's row of one policy (SPEC §1 goal task): counts and shares of missions
    reached without a collision, collided and timed out; the mean time (s) and the mean, median
    and worst path length over the straight line of the missions reached (None if none was)."""
    if any(r.mission is None for r in results):
        raise ValueError("an episode without a goal in a mission summary: evaluate with EnvConfig(goal=...)")
    n = len(results)
    reached = [r for r in results if r.mission["reached"]]
    collided = sum(r.crashed for r in results)
    timed_out = sum(r.mission["timed_out"] for r in results)
    ratios = [r.mission["path_over_straight"] for r in reached]
    goal = config.goal
    return {
        "goal_distance_m": goal.distance_m, "arrival_radius_m": goal.arrival_radius_m,
        "bearing_spread_rad": goal.bearing_spread_rad,
        "time_limit_s": config.goal_time_limit_steps(goal.distance_m) / config.policy_hz,
        "episodes": n, "reached": len(reached), "collided": int(collided), "timed_out": int(timed_out),
        "reached_rate": len(reached) / n if n else 0.0, "collided_rate": collided / n if n else 0.0,
        "timed_out_rate": timed_out / n if n else 0.0,
        "mean_time_s": float(np.mean([r.mission["time_s"] for r in reached])) if reached else None,
        "path_over_straight": float(np.mean(ratios)) if ratios else None,
        "path_over_straight_median": float(np.median(ratios)) if ratios else None,
        "path_over_straight_max": float(np.max(ratios)) if ratios else None,
    }


def _paper_row(policy_name: str):
    row = paper.TABLE_I.get(policy_name)
    if row is None:
        return None
    return {"obstacles_encountered": row[0], "crashes": row[1], "avoidance_rate": row[2],
            "fig8": paper.FIG8[policy_name]}


# -- running many episodes, optionally in several processes ---------------------------------
_worker_envs = None
_worker_policy = None


def _envs_for(policy, config: EnvConfig, envs_per_worker: int) -> list:
    """The envs one process flies ``policy`` in: one unless it batches."""
    from deepflight.sim.env import ForestEnv

    return [ForestEnv(config) for _ in range(envs_per_worker if batches(policy) else 1)]


def _worker_init(policy_factory, config, envs_per_worker=1):
    global _worker_envs, _worker_policy
    _worker_policy = policy_factory()
    _worker_envs = _envs_for(_worker_policy, config, envs_per_worker)


def _worker_run(seed_and_path):
    seed, keep_path = seed_and_path
    return run_episode(_worker_envs[0], _worker_policy, seed, keep_path)


def _worker_run_chunk(jobs):
    return run_episodes(_worker_envs, _worker_policy, jobs)


def evaluate(policy_factory, episodes: int, seed: int, config: EnvConfig | None = None,
             workers: int = 1, progress: bool = True, keep_paths: int = 0, label: str = "",
             envs_per_worker: int = 1) -> list:
    """Run ``episodes`` episodes (seeds ``seed .. seed + episodes - 1``); returns EpisodeResults.

    ``policy_factory`` builds a fresh policy (called once per process); ``keep_paths`` keeps
    the paths of the first that many episodes, for trajectory plots. ``envs_per_worker`` > 1
    flies that many episodes side by side in each process with one batched forward pass per
    step (:func:`run_episodes`; a policy that does not batch flies one): the same results.
    """
    if episodes < 1:
        raise ValueError(f"episodes={episodes} must be >= 1")
    if workers < 1:
        raise ValueError(f"workers={workers} must be >= 1")
    if envs_per_worker < 1:
        raise ValueError(f"envs_per_worker={envs_per_worker} must be >= 1")
    config = config or EnvConfig()
    jobs = [(seed + i, i < keep_paths) for i in range(episodes)]
    envs_per_worker = min(envs_per_worker, -(-episodes // workers))  # no env without a forest to fly
    bar = progress_bar(episodes, label, progress)
    results, done = [], []

    def ended(result):
        done.append(result)
        advance_progress(bar, done)

    try:
        if workers == 1:
            policy = policy_factory()
            envs = _envs_for(policy, config, envs_per_worker)
            try:
                results = run_episodes(envs, policy, jobs, ended)
            finally:
                for env in envs:
                    env.close()
        else:
            with ProcessPoolExecutor(workers, initializer=_worker_init,
                                     initargs=(policy_factory, config, envs_per_worker)) as pool:
                if envs_per_worker == 1:
                    for res in pool.map(_worker_run, jobs, chunksize=2):
                        results.append(res)
                        ended(res)
                else:  # chunks of a few episodes per env: the workers share the tail of the list
                    size = 2 * envs_per_worker
                    for chunk in pool.map(_worker_run_chunk, [jobs[i:i + size] for i in range(0, len(jobs), size)]):
                        for res in chunk:
                            results.append(res)
                            ended(res)
    finally:
        if bar is not None:
            bar.close()
    return results


def progress_bar(total: int, label: str, enabled: bool):
    """A progress bar counting episodes (None when disabled); shared with the Ray evaluation."""
    if not enabled:
        return None
    from deepflight.common.progress import progress

    return progress(total, label or "episodes", "ep")


def advance_progress(bar, results) -> None:
    if bar is None:
        return
    crashes = sum(r.crashed for r in results)
    enc = sum(r.obstacles_encountered for r in results)
    bar.set_postfix(crashes=crashes, avoid=f"{100 * avoidance_rate(crashes, enc):.1f}%",
                    dist=f"{np.mean([r.distance_m for r in results]):.1f}m", refresh=False)
    bar.update(1)  # redraws with the postfix, at the bar's interval


# -- reporting --------------------------------------------------------------------------------
def format_table(summaries: list) -> str:
    """Table I of the paper, our rows beside the paper's."""
    head = f"{'policy':<12}{'episodes':>9}{'encountered':>13}{'crashes':>9}{'avoidance':>11}" \
           f"{'P(50 m)':>9}{'mean dist':>11}{'net/path':>10}   paper (enc / crashes / avoid)"
    lines = [head, "-" * len(head)]
    for s in summaries:
        p = s.get("paper")
        ref = f"{p['obstacles_encountered']} / {p['crashes']} / {100 * p['avoidance_rate']:.0f} %" if p else "-"
        lines.append(f"{s['policy']:<12}{s['episodes']:>9}{s['obstacles_encountered']:>13}{s['crashes']:>9}"
                     f"{100 * s['avoidance_rate']:>10.1f}%{s['collision_free']['50']:>9.2f}"
                     f"{s['mean_distance_m']:>10.1f}m{s['net_over_path']:>10.2f}   {ref}")
    return "\n".join(lines)


def format_mission_table(summaries: list) -> str:
    """The mission table (SPEC §1 goal task): one row per policy; time and path over the
    straight line are means over the missions reached, ``flown`` the mean path of all."""
    m0 = summaries[0]["mission"] if summaries else None
    title = "" if m0 is None else (f"missions: goal {m0['goal_distance_m']:g} m, arrival within "
                                   f"{m0['arrival_radius_m']:g} m, time limit {m0['time_limit_s']:g} s, "
                                   f"forest {summaries[0]['forest']}")
    head = f"{'policy':<20}{'missions':>9}{'reached':>10}{'collided':>10}{'timed out':>11}"            f"{'mean time':>11}{'path/line':>11}{'flown':>9}"
    lines = [title, head, "-" * len(head)]
    for s in summaries:
        m = s["mission"]
        t = f"{m['mean_time_s']:.1f}s" if m["mean_time_s"] is not None else "-"
        ratio = f"{m['path_over_straight']:.3f}" if m["path_over_straight"] is not None else "-"
        lines.append(f"{s['policy']:<20}{m['episodes']:>9}{100 * m['reached_rate']:>9.1f}%"
                     f"{100 * m['collided_rate']:>9.1f}%{100 * m['timed_out_rate']:>10.1f}%{t:>11}{ratio:>11}"
                     f"{s['mean_distance_m']:>8.1f}m")
    return "\n".join(lines)


def write_json(summary, path: str) -> None:
    """Write atomically: a crash mid-write never leaves a truncated JSON behind."""
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(summary, f, indent=1)
    os.replace(tmp, path)


def plot_collision_free(summaries: list, path: str) -> None:
    """Fig. 8: collision-free probability against distance, one curve per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for s in summaries:
        xs = [0] + DISTANCES_M
        ys = [1.0] + [s["collision_free"][str(d)] for d in DISTANCES_M]
        ax.step(xs, ys, where="post", label=f"{s['policy']} ({s['episodes']} ep, "
                f"{100 * s['avoidance_rate']:.0f} % avoided)")
    ax.axvline(12, color="0.6", lw=0.8, ls=":")
    ax.axhline(0.2, color="0.6", lw=0.8, ls=":")
    ax.set_xlim(0, 100)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("distance flown (m)")
    ax.set_ylabel("collision-free probability (Kaplan–Meier)")
    ax.set_title("Collision-free probability against distance (paper Fig. 8)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def plot_trajectories(env_config: EnvConfig, results: list, path: str, title: str = "") -> None:
    """Fig. 9: top-down paths of the episodes whose paths were kept, each in its own forest."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from deepflight.sim.forest import scripted_forest
    from deepflight.sim.topdown import draw_topdown

    kept = [r for r in results if r.path]
    if not kept:
        raise ValueError("no episode paths were kept")
    n = len(kept)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False)
    for ax, r in zip(axes.ravel(), kept):
        forest = scripted_forest(r.cylinders, env_config.forest.cylinder_height_m)
        m = r.mission
        draw_topdown(ax, forest, [r.path], margin_m=_PLOT_MARGIN_M, crashed=[r.crashed],
                     zone_m=env_config.reward.safe_distance_m, goal=m["goal"] if m else None,
                     arrival_radius_m=env_config.goal.arrival_radius_m if m else 0.0)
        if m:
            end = "reached" if m["reached"] else ("crash" if r.crashed else "timed out")
            ax.set_title(f"seed {r.seed}: {end}, {r.distance_m:.0f} m, {m['time_s']:.0f} s", fontsize=9)
        else:
            ax.set_title(f"seed {r.seed}: {r.distance_m:.0f} m, {'crash' if r.crashed else 'no crash'}", fontsize=9)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


def _save(fig, path: str) -> None:
    import matplotlib.pyplot as plt

    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
