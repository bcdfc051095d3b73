"""Gymnasium environment ``deepflight/Forest-v0``: fly through a cylinder forest by yaw rate.

## Description
A quadrotor flies at a constant 1.0 m/s forward and 2.0 m altitude through a random
forest of vertical cylinders (radius 0.5 m, 6 m tall) and may only choose its yaw rate.
It sees the world through a forward camera; a 2D laser, invisible to the policy, scores it.
This is the MDP of "Deep Flight" (Madaan et al.), SPEC §1.

## Action space
``Discrete(9)``: action ``i`` commands a yaw rate of ``0.2 * (i - 4)`` rad/s, from -0.8
(clockwise seen from above) through 0 (``i = 4``, straight) to +0.8 (counter-clockwise),
FLU body frame (REP-103). Held for 0.1 s (the 10 Hz policy rate) over 24 physics ticks
of the 240 Hz velocity / yaw-rate PID controller.

## Observation space
``Box(0, 255, (4, 84, 84), uint8)``: the last four 84x84 grayscale camera frames, oldest
first, 0.1 s apart. 60° horizontal field of view with a 4:3 projection squashed into the
square, as the paper's resize of its 640x480 camera did. The first observation of an
episode repeats the first frame four times.

## Rewards
With ``d_obs`` the smallest laser range (270° scan, 1081 beams, 30 m): ``+0.25`` when
``d_obs > 2.0`` m; linear from 0 at 2.0 m to -5 at 0.75 m; ``-10`` below 0.75 m (crash).

## Starting state
The forest centre (0, 0) at 2.0 m, yaw uniform in [0, 2π), already flying at 1.0 m/s.
No cylinder surface within 3 m of the start. A new layout every episode, drawn from the
episode's seed; the forest reaches at least 100 m in every direction.

## Forests
``gym.make("deepflight/Forest-v0", forest="dense")`` picks one of SPEC §1's named forests
(:data:`deepflight.sim.config.FORESTS`): ``paper`` (the default), the authors' released
generator — one cylinder per 6 × 5 m cell of a jittered grid on the world axes, 0.033/m²,
with free lanes between the rows — or ``dense``, uniform random centres at 0.066/m².

## Looks
``gym.make("deepflight/Forest-v0", looks="randomized")`` (or ``EnvConfig(looks=...)``): how
the world and the camera look (:mod:`deepflight.sim.looks`). ``plain`` (the default) is the
paper's grey world and perfect camera; ``randomized`` draws textures, colours, lighting,
shadows and camera effects from the episode's seed (training); ``unseen`` draws from ranges
and texture families ``randomized`` never draws (evaluation only). Looks change pixels only;
the forest of a seed is the same in every look. ``info["looks"]`` names the look,
``env.look`` holds the drawn parameters.

## Goal task (optional, SPEC §1)
``gym.make("deepflight/Forest-v0", goal=100.0)`` (or ``EnvConfig(goal=GoalConfig(...))``,
:class:`deepflight.sim.config.GoalConfig`): each episode gets a goal point 100 m from the
start at a bearing from the start heading drawn from the seed on a stream of its own
(:mod:`deepflight.sim.goal`: the forest and the start of a seed stay the same). The
observation stays the camera's; the goal is in ``info``. Off by default: then nothing of this
section applies and every episode is the paper's.

## Episode end
Terminated on a crash (``d_obs < 0.75`` m); truncated after 1000 steps (100 s). With a goal:
also terminated on arrival within ``GoalConfig.arrival_radius_m`` (2 m), and truncated at
``GoalConfig.time_factor`` times the straight flight's time (200 s for 100 m) instead of
after 1000 steps.

## Options of ``reset``
``{"obstacles": [(x, y, radius), ...], "start": (x, y, yaw)}`` (ENU, metres, radians)
builds a scripted scene instead of a random one; either key may be given alone. With a goal
configured, ``"goal": (x, y)`` places it instead of the draw.

## Info
``d_obs_m``, ``crashed``, ``distance_m`` (path flown this episode),
``obstacles_encountered``, ``pose`` (x, y, yaw), ``t_s`` and ``step``. With a goal also
``goal_distance_m``, ``goal_bearing_rad`` (FLU: from the heading, > 0 to the left, in
[-π, π)), ``goal`` (x, y) and ``reached`` (arrived without a crash).

## Rewards with a goal
The paper's, unchanged, unless ``GoalConfig.progress_reward`` (opt-in) adds that much per
metre of distance to the goal gained this step (negative when it grows).
"""
from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from deepflight.common.goal import goal_relative
from deepflight.common.sensors import observation_shape
from deepflight.sim import sensors
from deepflight.common.preprocess import to_policy_frame
from deepflight.sim.config import EnvConfig, GoalConfig, forest_config
from deepflight.sim.forest import Forest, scripted_forest, start_yaw_and_forest
from deepflight.sim.goal import draw_goal, parse_goal
from deepflight.sim.looks import PLAIN, draw_look
from deepflight.sim.metrics import EncounterTracker
from deepflight.sim.reward import is_crash, reward
from deepflight.sim.vehicle import ControlCommand
from deepflight.sim.world import ForestWorld


def _parse_start(start):
    try:
        x, y, yaw = (float(v) for v in start)
    except (TypeError, ValueError):
        raise ValueError(f"options['start']={start!r} must be a triple (x, y, yaw)") from None
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise ValueError(f"options['start']={start!r} has a non-finite value")
    return x, y, yaw


class ForestEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None, forest=None, looks=None,
                 goal=None, sensor=None):
        self.config = config if config is not None else EnvConfig()
        if not isinstance(self.config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig, got {type(self.config).__name__}")
        if forest is not None:  # a name of SPEC §1 ("paper", "dense") or a ForestConfig
            self.config = replace(self.config, forest=forest_config(forest))
        if looks is not None:  # "plain", "randomized" or "unseen" (SPEC §1)
            self.config = replace(self.config, looks=looks)
        if goal is not None:  # a GoalConfig, or the goal's distance in metres (SPEC §1 goal task)
            if not isinstance(goal, GoalConfig):
                if isinstance(goal, bool) or not isinstance(goal, (int, float)):
                    raise ValueError(f"goal={goal!r} must be a GoalConfig or a distance in metres")
                goal = GoalConfig(distance_m=float(goal))
            self.config = replace(self.config, goal=goal)
        if sensor is not None:  # "rgb", "depth" or "laser" (SPEC §1)
            self.config = replace(self.config, sensor=sensor)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is not supported; use one of "
                             f"{self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        cfg = self.config
        self.observation_space = spaces.Box(0, 255, observation_shape(cfg.sensor), np.uint8)
        self._sensor_model = None  # the episode's error model (depth, laser), drawn at reset
        self._sensor_rng = None
        self.action_space = spaces.Discrete(cfg.n_actions)
        self._ticks = int(round(cfg.vehicle.physics_hz / cfg.policy_hz))
        self.world = ForestWorld(cfg.vehicle, cfg.camera, cfg.laser)
        self._tracker = EncounterTracker(cfg.reward.safe_distance_m)
        self._stack = np.zeros(self.observation_space.shape, np.uint8)
        self._last_rgb: np.ndarray | None = None
        self.forest: Forest | None = None
        self.look = PLAIN  # this episode's look (deepflight.sim.looks), drawn from its seed
        self.trajectory: list = []  # [(x, y, yaw)] per step, for top-down plots
        self._steps = 0
        self._distance_m = 0.0
        self._done = True
        self.goal: tuple | None = None  # this episode's goal (x, y), with EnvConfig.goal
        self._goal_steps = 0  # the goal's time limit, in policy steps
        self._goal_distance_m = 0.0

    # -- gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        cfg = self.config
        options = dict(options or {})
        unknown = set(options) - {"obstacles", "start", "goal"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: 'obstacles', 'start', 'goal'")
        if "goal" in options and cfg.goal is None:
            raise ValueError("options['goal'] needs the goal task: EnvConfig(goal=GoalConfig(...)) or goal= at make")
        start = _parse_start(options["start"]) if "start" in options else None
        scripted_goal = parse_goal(options["goal"]) if "goal" in options else None
        x, y = start[:2] if start else (0.0, 0.0)
        if "obstacles" in options:
            yaw = float(self.np_random.uniform(0.0, 2 * math.pi))
            forest = scripted_forest(options["obstacles"], cfg.forest.cylinder_height_m)
        else:
            yaw, forest = start_yaw_and_forest(cfg.forest, self.np_random, (x, y))
        if start:
            yaw = start[2]
        self.forest = forest
        if cfg.looks == "plain":
            self.look = PLAIN
        else:  # drawn on a stream of its own, after the forest: the forest is the same in every look
            look_seed = seed if seed is not None else int(self.np_random.integers(2 ** 62))
            self.look = draw_look(cfg.looks, look_seed, cfg.plain_share)
        self.goal = None
        if cfg.goal is not None:  # on a stream of its own too, after the forest and the look
            if scripted_goal is None:
                goal_seed = seed if seed is not None else int(self.np_random.integers(2 ** 62))
                scripted_goal = draw_goal(cfg.goal, goal_seed, (x, y, yaw))
            self.goal = scripted_goal
            straight_m = math.hypot(self.goal[0] - x, self.goal[1] - y)
            if straight_m <= cfg.goal.arrival_radius_m:
                raise ValueError(f"options['goal']={self.goal!r} is within the arrival radius "
                                 f"({cfg.goal.arrival_radius_m:g} m) of the start")
            self._goal_steps = cfg.goal_time_limit_steps(straight_m)
        self.world.reset(forest, x, y, cfg.altitude_m, yaw, cfg.forward_speed_m_s, look=self.look)
        if cfg.sensor != "rgb":  # the error model as the look perturbs it, and its noise: the seed's own streams
            sensor_seed = seed if seed is not None else int(self.np_random.integers(2 ** 62))
            self._sensor_model = sensors.model_for(cfg.sensor, cfg.looks, sensor_seed)
            self._sensor_rng = sensors.noise_rng(sensor_seed)
        self._tracker.reset()
        self._steps = 0
        self._distance_m = 0.0
        s = self.world.state()
        self.trajectory = [(s.x, s.y, s.yaw)]
        frame = self._capture(s)
        self._stack[:] = frame
        d_obs, idx, ranges = self._laser(s)
        self._tracker.update(idx, ranges)
        self._done = False
        info = self._info(s, d_obs, False)
        if self.goal is not None:
            self._goal_distance_m = info["goal_distance_m"]
        return self._stack.copy(), info

    def step(self, action):
        if self._done:
            raise RuntimeError("episode is over: call reset() before step()")
        a = self._check_action(action)
        cfg = self.config
        cmd = ControlCommand(forward_m_s=cfg.forward_speed_m_s, yaw_rate_rad_s=cfg.yaw_rate_of(a),
                             altitude_m=cfg.altitude_m)
        prev = self.trajectory[-1]
        self.world.step(cmd, self._ticks)
        s = self.world.state()
        self._steps += 1
        self._distance_m += math.hypot(s.x - prev[0], s.y - prev[1])
        self.trajectory.append((s.x, s.y, s.yaw))
        d_obs, idx, ranges = self._laser(s)
        self._tracker.update(idx, ranges)
        crashed = is_crash(d_obs, cfg.reward)
        r = reward(d_obs, cfg.reward)
        frame = self._capture(s)
        self._stack[:-1] = self._stack[1:]
        self._stack[-1] = frame
        info = self._info(s, d_obs, crashed)
        if self.goal is None:
            terminated = crashed
            truncated = (not crashed) and self._steps >= cfg.max_steps
        else:
            terminated = crashed or info["reached"]
            truncated = (not terminated) and self._steps >= self._goal_steps
            r += cfg.goal.progress_reward * (self._goal_distance_m - info["goal_distance_m"])
            self._goal_distance_m = info["goal_distance_m"]
        self._done = terminated or truncated
        return self._stack.copy(), r, terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array":
            return None if self._last_rgb is None else self._last_rgb.copy()
        return None

    def close(self):
        self.world.close()

    # -- internals ----------------------------------------------------------------------
    def _check_action(self, action) -> int:
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise ValueError(f"action must be an integer in 0..{self.config.n_actions - 1}, got {action!r}")
        if not 0 <= int(action) < self.config.n_actions:
            raise ValueError(f"action {int(action)} is outside 0..{self.config.n_actions - 1}")
        return int(action)

    def _capture(self, s) -> np.ndarray:
        """The sensor's reading of state ``s`` as one frame of the observation."""
        sensor = self.config.sensor
        if sensor == "rgb" or self.render_mode == "rgb_array":
            rgb = self.world.render(s)
            self._last_rgb = rgb
            if sensor == "rgb":
                return to_policy_frame(rgb)
        if sensor == "laser":
            return sensors.laser_frame(self._sensor_model, self.world.laser_scan_fast(s), self._sensor_rng,
                                       self.config.laser.range_m)
        return sensors.depth_frame(self._sensor_model, self.world.render_depth(s), self._sensor_rng)

    def _laser(self, s):
        idx, ranges = self.world.laser_min_ranges(s)
        finite = ranges[np.isfinite(ranges)]
        d_obs = float(min(finite.min(), self.config.laser.range_m)) if finite.size else self.config.laser.range_m
        return d_obs, idx, ranges

    def _info(self, s, d_obs: float, crashed: bool) -> dict:
        info = {
            "d_obs_m": d_obs,
            "crashed": bool(crashed),
            "distance_m": self._distance_m,  # path length flown
            "displacement_m": math.hypot(s.x - self.trajectory[0][0], s.y - self.trajectory[0][1]),  # from the start
            "obstacles_encountered": self._tracker.count,
            "pose": (s.x, s.y, s.yaw),
            "t_s": s.t_s,
            "step": self._steps,
            "looks": self.look.name,
        }
        if self.goal is not None:
            dist, bearing = goal_relative(s.x, s.y, s.yaw, *self.goal)
            info.update(goal_distance_m=dist, goal_bearing_rad=bearing, goal=self.goal,
                        reached=(not crashed) and dist <= self.config.goal.arrival_radius_m)
        return info
