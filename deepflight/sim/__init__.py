"""The pybullet forest world and the Gymnasium environment ``deepflight/Forest-v0``.

Importing this package registers the environment.
"""
from gymnasium.envs.registration import register, registry

from deepflight.sim.config import (CameraConfig, EnvConfig, ForestConfig, LaserConfig, RewardConfig,
                                   VehicleConfig)

ENV_ID = "deepflight/Forest-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="deepflight.sim.env:ForestEnv", max_episode_steps=None)

__all__ = ["ENV_ID", "CameraConfig", "EnvConfig", "ForestConfig", "LaserConfig", "RewardConfig",
           "VehicleConfig"]
