"""``deepflight export``: write and verify the onboard model files (TorchScript, int8, ONNX)."""
from __future__ import annotations

import argparse
import sys


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", metavar="CHECKPOINT", help="a training checkpoint (.pt)")
    p.add_argument("--out", default="models", metavar="DIR",
                   help="folder for dqn.ts, dqn_int8.ts, dqn.onnx and export.json (default: models)")
    p.add_argument("--calibration-frames", type=int, default=300, metavar="N",
                   help="simulator frames the int8 activation ranges are calibrated on (default: 300)")
    p.add_argument("--heldout-frames", type=int, default=500, metavar="N",
                   help="other frames the exports are verified on (default: 500)")
    p.add_argument("--int8-min-agreement", type=float, default=None, metavar="FRACTION",
                   help="share of held-out frames whose int8 argmax must match float32 (default: 0.99)")
    p.add_argument("--int8-float-hidden", action="store_true",
                   help="keep the hidden layer (3136 -> 512) float in dqn_int8.ts as well as the output layer: "
                        "only the convolutions are int8; the file is 4x larger and agrees with float32 more often")
    p.add_argument("--int8-float-conv3", action="store_true",
                   help="keep the third convolution float as well (and so the hidden and output layers): only "
                        "the first two convolutions are int8, 6.0 M of the 9.3 M multiply-adds")
    p.add_argument("--int8-adaround-iterations", type=int, default=None, metavar="N",
                   help="optimizer steps per int8 layer for AdaRound's choice of rounding each weight down or up "
                        "(default: 1000; 0: round every weight to its nearest step)")


def main(args) -> int:
    from deepflight.policy.checkpoint import ModelFileError
    from deepflight.policy.export import ADAROUND_ITERATIONS, INT8_MIN_AGREEMENT, ExportError, export

    agreement = INT8_MIN_AGREEMENT if args.int8_min_agreement is None else args.int8_min_agreement
    adaround = ADAROUND_ITERATIONS if args.int8_adaround_iterations is None else args.int8_adaround_iterations
    try:
        if not 0.0 <= agreement <= 1.0:
            raise ExportError(f"--int8-min-agreement {agreement}: must be in [0, 1]")
        report = export(args.checkpoint, args.out, calibration_frames=args.calibration_frames,
               heldout_frames=args.heldout_frames, min_int8_agreement=agreement,
               int8_float_hidden=args.int8_float_hidden, adaround_iterations=adaround,
               int8_float_conv3=args.int8_float_conv3)
    except (ModelFileError, ExportError) as e:
        print(f"deepflight export: error: {e}", file=sys.stderr)
        return 2
    from deepflight.policy.export import INT8_FILE, ONNX_FILE, TS_FILE

    int8 = report.get(INT8_FILE, {}).get("written", True)
    files = [TS_FILE] + ([INT8_FILE] if int8 else []) + [ONNX_FILE]
    print(f"wrote {args.out}/{', '.join(files)} and export.json"
          + ("" if int8 else f" (no {INT8_FILE}: it missed its argmax gate, see export.json)"))
    return 0
