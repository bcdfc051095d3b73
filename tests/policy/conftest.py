"""Model files for the export and model-policy tests, exported once per session into a
temporary folder."""
from __future__ import annotations

import pytest
from modelfiles import CALIBRATION_FRAMES, COLUMN_NET_MIN_AGREEMENT, HELDOUT_FRAMES, column_network, write_checkpoint


@pytest.fixture(scope="session")
def exported(tmp_path_factory):
    """(folder, report, network, checkpoint path) of one export of the column network."""
    from deepflight.policy.export import export

    root = tmp_path_factory.mktemp("export")
    net = column_network()
    ckpt = write_checkpoint(root / "column.pt", net)
    out = root / "models"
    report = export(ckpt, str(out), calibration_frames=CALIBRATION_FRAMES, heldout_frames=HELDOUT_FRAMES,
                    min_int8_agreement=COLUMN_NET_MIN_AGREEMENT, adaround_iterations=100, log=lambda *_: None)
    return out, report, net, ckpt


@pytest.fixture(scope="session")
def heldout_frames(exported):
    """The export's held-out frames, collected again (the same seeds give the same frames)."""
    import numpy as np

    from deepflight.policy.export import heldout_frames

    return np.concatenate(list(heldout_frames(exported[2], HELDOUT_FRAMES).values()))
