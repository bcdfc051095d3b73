"""Checkpoints of small hand-made networks for the export and model-policy tests."""
from __future__ import annotations

import torch

from deepflight.policy.checkpoint import save_checkpoint
from deepflight.policy.network import QNetwork

CALIBRATION_FRAMES = 64
HELDOUT_FRAMES = 200
# The column network is hand-made, not trained. Flying down the gaps between trunks its
# neighbouring actions are near-ties, and its int8 copy agrees on only about 87 % of held-out
# frames (97 % in plain looks, 67 % in randomized ones, whose textures and bright skies give
# its brightest-column rule more near-ties), well short of what a shipped policy must reach
# (0.99, the export's default, in every look). The tests check the agreement figures and
# their gates, not that this network reaches 0.99.
COLUMN_NET_MIN_AGREEMENT = 0.5


def column_network() -> QNetwork:
    """A network whose greedy action steers towards the brightest column of the newest frame.

    Unlike a randomly initialised network (whose argmax is the same on almost every frame),
    its argmax changes with the picture, so argmax agreement between exports means something.
    Channel 0 of each conv layer averages its patch of channel 0 below (frame 3 for conv 1),
    the first 7 hidden units average the 7 columns of the 7x7 map, and Q[a] interpolates the
    column brightness at the column action a looks towards; small random weights elsewhere.
    """
    torch.manual_seed(0)
    net = QNetwork()
    c1, c2, c3 = net.features[0], net.features[2], net.features[4]
    h, out = net.head[0], net.head[2]
    with torch.no_grad():
        for m in (c1, c2, c3, h, out):
            m.weight.mul_(0.1)
            m.bias.mul_(0.1)
        c1.weight[0, 3] += 1 / 64
        c2.weight[0, 0] += 1 / 16
        c3.weight[0, 0] += 1 / 9
        for j in range(7):
            h.weight[j, j:49:7] += 1 / 7
        for a in range(9):
            p = (8 - a) * 6 / 8  # action 0 turns right: the right-most column
            for j in range(7):
                out.weight[a, j] += 10 * max(0.0, 1 - abs(j - p))
    return net.eval()


def write_checkpoint(path, net: QNetwork | None = None, **extra) -> str:
    if net is None:
        torch.manual_seed(0)
        net = QNetwork()  # randomly initialised: its argmax hardly depends on the frame
    state = {"model": net.state_dict(), "n_actions": net.head[2].out_features,
             "in_channels": net.features[0].in_channels}
    state.update(extra)
    save_checkpoint(str(path), state)
    return str(path)
