"""The paper's Q-network (paper III-D, SPEC §2): the Nature-DQN convolutional stack.

Input ``uint8 (N, 4, 84, 84)``, scaled by 1/255 inside the model so exported files take raw
frames; conv 32x8x8/4, conv 64x4x4/2, conv 64x3x3/1, fully connected 512, 9 Q-values, ReLU
after every hidden layer. Output ``float32 (N, 9)``; the action is the argmax.
"""
from __future__ import annotations

import torch
from torch import nn

from deepflight.common.actions import N_ACTIONS

from deepflight.common.observation import FRAME_SIZE, STACK as IN_CHANNELS  # noqa: F401 (re-exported)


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
