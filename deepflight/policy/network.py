"""The Q-networks, one per sensor (SPEC §1 "sensor", §2).

:class:`QNetwork`, the paper's (paper III-D): the Nature-DQN convolutional stack, for the
``rgb`` and ``depth`` frames. Input ``uint8 (N, 4, 84, 84)``, scaled by 1/255 inside the
model so exported files take raw frames; conv 32x8x8/4, conv 64x4x4/2, conv 64x3x3/1, fully
connected 512, 9 Q-values, ReLU after every hidden layer. Output ``float32 (N, 9)``; the
action is the argmax.

:class:`ScanQNetwork`, for the ``laser``'s stack of scans ``uint8 (N, 4, 1081)``: the same
shape of network in one dimension, the 4 scans as channels over the 1081 beams (a 1-D
convolution shares its weights across bearings, as the 2-D one shares them across the
image): conv 32x8/4, conv 64x4/2, conv 64x3/2, fully connected 256, 9 Q-values. A beam is a
quarter of a degree, so the first layer sees 2 degrees, the last about 15 degrees of the scan.
"""
from __future__ import annotations

import torch
from torch import nn

from deepflight.common.actions import N_ACTIONS

from deepflight.common.observation import FRAME_SIZE, STACK as IN_CHANNELS  # noqa: F401 (re-exported)
from deepflight.common.sensors import LASER_BEAMS, check_sensor


class QNetwork(nn.Module):
    def __init__(self, n_actions: int = N_ACTIONS, in_channels: int = IN_CHANNELS):
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, 32, 8, stride=4), nn.ReLU(),
            nn.Conv2d(32, 64, 4, stride=2), nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=1), nn.ReLU(),
            nn.Flatten(),
        )
        self.head = nn.Sequential(nn.Linear(64 * 7 * 7, 512), nn.ReLU(), nn.Linear(512, n_actions))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(frames.float() * (1.0 / 255.0)))


class ScanQNetwork(nn.Module):
    def __init__(self, n_actions: int = N_ACTIONS, in_channels: int = IN_CHANNELS, beams: int = LASER_BEAMS):
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv1d(in_channels, 32, 8, stride=4), nn.ReLU(),
            nn.Conv1d(32, 64, 4, stride=2), nn.ReLU(),
            nn.Conv1d(64, 64, 3, stride=2), nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            width = self.features(torch.zeros(1, in_channels, beams)).shape[1]
        self.head = nn.Sequential(nn.Linear(width, 256), nn.ReLU(), nn.Linear(256, n_actions))

    def forward(self, scans: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(scans.float() * (1.0 / 255.0)))


def make_qnetwork(sensor: str = "rgb", n_actions: int = N_ACTIONS, in_channels: int = IN_CHANNELS) -> nn.Module:
    """The Q-network that reads ``sensor``'s observations."""
    check_sensor(sensor)
    return ScanQNetwork(n_actions, in_channels) if sensor == "laser" else QNetwork(n_actions, in_channels)
