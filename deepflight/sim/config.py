"""Configuration of the simulated world, one frozen object per part, each number with its source.

(paper) = Madaan et al., "Deep Flight"; (code) = the authors' Gazebo/ROS code; the rest are
this project's choices. Every object validates itself on construction, so a bad value
fails where it is written, with the field's name in the message.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from deepflight.common.actions import FORWARD_SPEED_M_S, N_ACTIONS, YAW_RATE_STEP_RAD_S, yaw_rate_of
from deepflight.common.looks import LOOKS
from deepflight.common.observation import STACK
from deepflight.common.sensors import LASER_BEAMS, LASER_FOV_DEG, LASER_RANGE_M, SENSORS


def _check(cond: bool, name: str, value, why: str) -> None:
    if not cond:
        raise ValueError(f"{name}={value!r} is out of range: {why}")


def _finite(obj) -> None:
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"{type(obj).__name__}.{f.name}={v!r} must be finite")


# Calibrated on the paper's Fig. 8 (80 % of straight-line UAVs crash within 12 m), see
# deepflight/sim/density_calibration.json for the run: `python benchmarks/calibrate_density.py`.
DEFAULT_DENSITY_PER_M2 = 0.066

LAYOUTS = ("grid", "poisson")


@dataclass(frozen=True)
class ForestConfig:
    """The cylinder forest (SPEC §1). ``layout`` picks the generator:

    * ``grid`` — the authors' released generator (code: ``make_a_brave_new_forest`` in
      ``envs/navigate_envs/gazebo_forest_cylinder_nav.py`` of github.com/madratman/deep_flight,
      15 × 10 trees): one cylinder per cell of a grid whose axes are world x/y, cells
      ``row_spacing_x_m`` × ``row_spacing_y_m``, each cylinder displaced uniformly within
      ±``jitter_x_m`` / ±``jitter_y_m`` (code: ±spacing_x/6 and ±spacing_y/2). SPEC §1 fixes
      the y rows at 5 m (±2.5 m); the revision read here (e275e78) has 6 m (±3 m) there.
      Where the authors' 15 × 10 block stood ahead of the start, here the grid is tiled
      without end around the start with a random phase per episode.
    * ``poisson`` — uniform random centres at ``density_per_m2`` (a homogeneous Poisson process).

    The named forests are :data:`FORESTS`; :func:`forest_config` looks one up.
    """

    name: str = "paper"  # what a run log, an eval JSON and a checkpoint record
    layout: str = "grid"
    cylinder_radius_m: float = 0.5  # (code)
    cylinder_height_m: float = 6.0  # (code)
    row_spacing_x_m: float = 6.0  # (code) grid rows along world x
    row_spacing_y_m: float = 5.0  # (code) grid rows along world y
    jitter_x_m: float = 1.0  # (code) ±1.0 m
    jitter_y_m: float = 2.5  # (code) ±2.5 m
    density_per_m2: float = DEFAULT_DENSITY_PER_M2  # cylinder centres per m², poisson layout only
    clear_radius_m: float = 3.0  # no cylinder surface within this of the start
    # Forest half-width: 100 m of flight in any direction plus the 30 m sensor range.
    half_extent_m: float = 135.0

    def __post_init__(self):
        _finite(self)
        _check(bool(self.name) and isinstance(self.name, str), "name", self.name, "must be a non-empty string")
        _check(self.layout in LAYOUTS, "layout", self.layout, f"must be one of {', '.join(LAYOUTS)}")
        _check(self.cylinder_radius_m > 0, "cylinder_radius_m", self.cylinder_radius_m, "must be > 0")
        _check(self.cylinder_height_m > 0, "cylinder_height_m", self.cylinder_height_m, "must be > 0")
        _check(0.5 <= self.row_spacing_x_m <= 100, "row_spacing_x_m", self.row_spacing_x_m, "must be in [0.5, 100]")
        _check(0.5 <= self.row_spacing_y_m <= 100, "row_spacing_y_m", self.row_spacing_y_m, "must be in [0.5, 100]")
        _check(0 <= self.jitter_x_m <= 100, "jitter_x_m", self.jitter_x_m, "must be in [0, 100]")
        _check(0 <= self.jitter_y_m <= 100, "jitter_y_m", self.jitter_y_m, "must be in [0, 100]")
        _check(0 <= self.density_per_m2 <= 0.5, "density_per_m2", self.density_per_m2, "must be in [0, 0.5]")
        _check(self.clear_radius_m >= 0, "clear_radius_m", self.clear_radius_m, "must be >= 0")
        _check(self.half_extent_m > self.clear_radius_m, "half_extent_m", self.half_extent_m,
               "must exceed clear_radius_m")

    @property
    def mean_density_per_m2(self) -> float:
        """Cylinder centres per m² (grid: one per cell, 1/30 = 0.033 for the paper's forest)."""
        if self.layout == "grid":
            return 1.0 / (self.row_spacing_x_m * self.row_spacing_y_m)
        return self.density_per_m2


# The named forests of SPEC §1. ``paper`` is the default everywhere.
FORESTS = {
    "paper": ForestConfig(),
    "dense": ForestConfig(name="dense", layout="poisson"),
}
DEFAULT_FOREST = "paper"


def forest_config(name=None) -> ForestConfig:
    """The named forest ``name`` (None: the default; a ForestConfig passes through);
    ValueError listing the choices."""
    if isinstance(name, ForestConfig):
        return name
    if name is None:
        name = DEFAULT_FOREST
    if name not in FORESTS:
        raise ValueError(f"unknown forest {name!r}: choose one of {', '.join(FORESTS)}")
    return FORESTS[name]


@dataclass(frozen=True)
class VehicleConfig:
    """A Matrice-100-like quadrotor and its velocity / yaw-rate PID controller (paper III-B)."""

    mass_kg: float = 2.4  # DJI Matrice 100 with TB47D battery
    size_m: tuple = (0.65, 0.65, 0.25)  # collision box: wheelbase 650 mm
    physics_hz: float = 240.0  # (paper) PID and physics rate
    max_accel_m_s2: float = 4.0  # horizontal acceleration limit of the velocity loop
    max_climb_m_s: float = 3.0
    max_yaw_rate_rad_s: float = 2.0
    kp_vel: float = 5.0  # 1/s, horizontal velocity loop
    ki_vel: float = 1.0  # 1/s², removes residual steady-state error
    kp_alt: float = 2.0  # 1/s, altitude -> climb rate
    kp_climb: float = 6.0  # 1/s, climb rate -> vertical acceleration
    kp_yaw_rate: float = 25.0  # 1/s, yaw-rate loop bandwidth
    kp_att: float = 60.0  # 1/s², roll/pitch held level
    kd_att: float = 15.0  # 1/s

    def __post_init__(self):
        _finite(self)
        _check(self.mass_kg > 0, "mass_kg", self.mass_kg, "must be > 0")
        _check(len(self.size_m) == 3 and all(s > 0 for s in self.size_m), "size_m", self.size_m,
               "must be three positive lengths")
        _check(10 <= self.physics_hz <= 2000, "physics_hz", self.physics_hz, "must be in [10, 2000]")
        for name in ("max_accel_m_s2", "max_climb_m_s", "max_yaw_rate_rad_s", "kp_vel", "kp_alt",
                     "kp_climb", "kp_yaw_rate", "kp_att", "kd_att"):
            _check(getattr(self, name) > 0, name, getattr(self, name), "must be > 0")
        _check(self.ki_vel >= 0, "ki_vel", self.ki_vel, "must be >= 0")


@dataclass(frozen=True)
class CameraConfig:
    """The forward camera (SPEC §1)."""

    hfov_deg: float = 60.0  # horizontal field of view
    aspect: float = 4.0 / 3.0  # the paper's 640x480 camera
    # Render resolution. 84x84 with the 4:3 projection is what the paper's resize produced
    # (4:3 squashed into a square) and is the fastest; larger renders are reduced by
    # deepflight.common.preprocess.to_policy_frame.
    width_px: int = 84
    height_px: int = 84
    near_m: float = 0.05
    range_m: float = 30.0  # far clip plane, equal to the laser range
    forward_offset_m: float = 0.2  # lens ahead of the body centre
    cylinder_gray: int = 100  # plain grey cylinders...
    ground_gray: int = 170  # ...on a lighter ground (low texture)
    sky_gray: int = 230

    def __post_init__(self):
        _finite(self)
        _check(10 <= self.hfov_deg <= 170, "hfov_deg", self.hfov_deg, "must be in [10, 170]")
        _check(0.25 <= self.aspect <= 4, "aspect", self.aspect, "must be in [0.25, 4]")
        _check(16 <= self.width_px <= 4096, "width_px", self.width_px, "must be in [16, 4096]")
        _check(16 <= self.height_px <= 4096, "height_px", self.height_px, "must be in [16, 4096]")
        _check(0 < self.near_m < self.range_m, "near_m", self.near_m, "must be in (0, range_m)")
        for name in ("cylinder_gray", "ground_gray", "sky_gray"):
            _check(0 <= getattr(self, name) <= 255, name, getattr(self, name), "must be in [0, 255]")

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2 * math.atan(math.tan(math.radians(self.hfov_deg) / 2) / self.aspect))


@dataclass(frozen=True)
class LaserConfig:
    """The horizontal 2D laser: reward and metrics only, never policy input (paper)."""

    fov_deg: float = 270.0
    beams: int = 1081
    range_m: float = 30.0

    def __post_init__(self):
        _finite(self)
        _check(0 < self.fov_deg <= 360, "fov_deg", self.fov_deg, "must be in (0, 360]")
        _check(2 <= self.beams <= 100000, "beams", self.beams, "must be in [2, 100000]")
        _check(self.range_m > 0, "range_m", self.range_m, "must be > 0")


@dataclass(frozen=True)
class RewardConfig:
    """The paper's reward on the smallest laser range d_obs (paper III-A)."""

    safe_distance_m: float = 2.0  # beyond: +0.25; also the "encounter" distance
    crash_distance_m: float = 0.75  # below: crash
    safe_reward: float = 0.25
    edge_penalty: float = -5.0  # reward at crash_distance_m, linear up to 0 at safe_distance_m
    crash_reward: float = -10.0

    def __post_init__(self):
        _finite(self)
        _check(0 < self.crash_distance_m < self.safe_distance_m, "crash_distance_m",
               self.crash_distance_m, "must be in (0, safe_distance_m)")


@dataclass(frozen=True)
class GoalConfig:
    """The goal task (SPEC §1 "goal task"), off unless ``EnvConfig.goal`` holds one.

    Each episode gets a goal point ``distance_m`` from the start, at a bearing from the start
    heading drawn uniformly in ±``bearing_spread_rad`` from the episode's seed on a stream of
    its own (:mod:`deepflight.sim.goal`), so the forest and the start of a seed are the same
    with and without a goal. The episode terminates on arrival within ``arrival_radius_m``
    (``info["reached"]``) as well as on a crash, and is truncated at ``time_factor`` times
    the straight flight's time (instead of ``EnvConfig.max_steps``).
    """

    distance_m: float = 100.0  # from the start; SPEC §1's example, the paper's 100 m of forest
    bearing_spread_rad: float = math.pi  # from the start heading, uniform in ±this; π: any direction
    arrival_radius_m: float = 2.0  # reached within this of the goal: the reward's safe distance
    # Time limit = time_factor × the start-to-goal distance / forward speed: 200 s for 100 m,
    # room for a path of twice the straight line (the target is at most 1.3 times).
    time_factor: float = 2.0
    # Opt-in shaping: this much reward per metre flown toward the goal (less away), added to
    # the paper's reward; 0 (the default) leaves the paper's reward alone.
    progress_reward: float = 0.0

    def __post_init__(self):
        _finite(self)
        _check(self.distance_m > 0, "distance_m", self.distance_m, "must be > 0 (metres from the start)")
        _check(self.arrival_radius_m > 0, "arrival_radius_m", self.arrival_radius_m, "must be > 0")
        _check(self.arrival_radius_m < self.distance_m, "arrival_radius_m", self.arrival_radius_m,
               f"must be below distance_m ({self.distance_m:g} m): the start would already be there")
        _check(0 <= self.bearing_spread_rad <= math.pi, "bearing_spread_rad", self.bearing_spread_rad,
               "must be in [0, π]")
        _check(self.time_factor >= 1, "time_factor", self.time_factor,
               "must be >= 1 (below, even the straight line times out)")
        _check(self.progress_reward >= 0, "progress_reward", self.progress_reward, "must be >= 0")


@dataclass(frozen=True)
class EnvConfig:
    """The MDP around the world (SPEC §1)."""

    forest: ForestConfig = field(default_factory=ForestConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    laser: LaserConfig = field(default_factory=LaserConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    policy_hz: float = 10.0  # (paper) one action per 0.1 s
    forward_speed_m_s: float = FORWARD_SPEED_M_S  # (paper)
    altitude_m: float = 2.0  # (code)
    yaw_rate_step_rad_s: float = YAW_RATE_STEP_RAD_S  # (paper) action i -> 0.2 * (i - 4) rad/s
    n_actions: int = N_ACTIONS  # (paper)
    stack: int = STACK  # (paper) frames per observation
    max_steps: int = 1000  # 100 s, then truncated
    # How the world and the camera look (SPEC §1, deepflight.sim.looks): plain (the paper's),
    # randomized (drawn per episode from its seed; training) or unseen (held out, evaluation).
    looks: str = "plain"
    # randomized only: this share of episodes (drawn from the seed) is flown in plain looks,
    # so a policy trained in randomized looks keeps seeing the paper's world too
    plain_share: float = 0.0
    # The goal task (SPEC §1): None (the default) is the paper's MDP, with no goal.
    goal: GoalConfig | None = None
    # What the policy sees (SPEC §1 "sensor"): rgb (the camera, the paper's), depth (metric
    # depth, a stereo camera's errors) or laser (the 2D scan, a scanner's errors); the errors
    # are deepflight.sim.sensors', the observation's encoding deepflight.common.sensors'.
    sensor: str = "rgb"

    def __post_init__(self):
        _finite(self)
        _check(1 <= self.policy_hz <= self.vehicle.physics_hz, "policy_hz", self.policy_hz,
               "must be in [1, physics_hz]")
        _check(0 <= self.forward_speed_m_s <= 10, "forward_speed_m_s", self.forward_speed_m_s,
               "must be in [0, 10]")
        _check(0.5 <= self.altitude_m < self.forest.cylinder_height_m, "altitude_m", self.altitude_m,
               "must be in [0.5, cylinder_height_m)")
        _check(self.n_actions >= 1 and self.n_actions % 2 == 1, "n_actions", self.n_actions,
               "must be odd and >= 1 (the middle action flies straight)")
        _check(self.yaw_rate_step_rad_s >= 0, "yaw_rate_step_rad_s", self.yaw_rate_step_rad_s, "must be >= 0")
        _check(self.yaw_rate_step_rad_s * (self.n_actions // 2) <= self.vehicle.max_yaw_rate_rad_s,
               "yaw_rate_step_rad_s", self.yaw_rate_step_rad_s, "largest action exceeds max_yaw_rate_rad_s")
        _check(1 <= self.stack <= 16, "stack", self.stack, "must be in [1, 16]")
        # The runner, the network and every exported model fly the action map and the stack of
        # their one homes; an env with others would train a policy nothing else can fly.
        _check(self.n_actions == N_ACTIONS and self.yaw_rate_step_rad_s == YAW_RATE_STEP_RAD_S, "n_actions",
               (self.n_actions, self.yaw_rate_step_rad_s), f"the action map is {N_ACTIONS} actions "
               f"{YAW_RATE_STEP_RAD_S:g} rad/s apart (deepflight.common.actions), which the runner and models fly")
        _check(self.stack == STACK, "stack", self.stack,
               f"observations stack {STACK} frames (deepflight.common.observation), as the runner and models do")
        _check(self.max_steps >= 1, "max_steps", self.max_steps, "must be >= 1")
        _check(self.looks in LOOKS, "looks", self.looks, f"must be one of {', '.join(LOOKS)}")
        _check(self.sensor in SENSORS, "sensor", self.sensor, f"must be one of {', '.join(SENSORS)}")
        _check(self.sensor != "laser" or (self.laser.beams, self.laser.fov_deg, self.laser.range_m)
               == (LASER_BEAMS, LASER_FOV_DEG, LASER_RANGE_M), "laser", self.laser,
               "a laser policy reads SPEC §1's scan (270 deg, 1081 beams, 30 m): deepflight.common.sensors")
        _check(0 <= self.plain_share <= 1, "plain_share", self.plain_share, "must be in [0, 1]")
        _check(self.plain_share == 0 or self.looks == "randomized", "plain_share", self.plain_share,
               "only randomized looks mix in plain episodes")
        if self.goal is not None:
            _check(isinstance(self.goal, GoalConfig), "goal", self.goal, "must be a GoalConfig or None")
            _check(self.forward_speed_m_s > 0, "forward_speed_m_s", self.forward_speed_m_s,
                   "must be > 0 with a goal (the time limit is the straight flight's time)")
            reach = self.forest.half_extent_m - self.laser.range_m
            _check(self.goal.distance_m <= reach, "goal.distance_m", self.goal.distance_m,
                   f"the forest reaches {self.forest.half_extent_m:g} m from the start and the sensors "
                   f"{self.laser.range_m:g} m: a goal farther than {reach:g} m sees the forest end")

    def goal_time_limit_steps(self, distance_m: float) -> int:
        """Policy steps a goal ``distance_m`` away is given (``goal.time_factor`` times the straight flight)."""
        return int(math.ceil(self.goal.time_factor * distance_m / self.forward_speed_m_s * self.policy_hz - 1e-9))

    def yaw_rate_of(self, action: int) -> float:
        """Yaw rate (rad/s, FLU: > 0 turns counter-clockwise seen from above) of an action."""
        return yaw_rate_of(action, self.yaw_rate_step_rad_s, self.n_actions)
