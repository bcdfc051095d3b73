"""``deepflight average``: one network from the mean weights of several snapshots of a run."""
from __future__ import annotations

import argparse
import os
import sys


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoints", nargs="+", metavar="CHECKPOINT",
                   help="snapshots of one training run (runs/NAME/snapshots/step_N.pt, best.pt, checkpoint.pt)")
    p.add_argument("--out", required=True, metavar="FILE.pt",
                   help="the averaged network, a weights-only checkpoint (for deepflight export, eval, --init-from)")


def main(args) -> int:
    from deepflight.policy.checkpoint import ModelFileError, average_checkpoints, save_checkpoint

    try:
        if os.path.abspath(args.out) in {os.path.abspath(c) for c in args.checkpoints}:
            raise ModelFileError(f"--out {args.out} is one of the checkpoints to average")
        folder = os.path.dirname(os.path.abspath(args.out))
        if not os.path.isdir(folder):
            raise ModelFileError(f"cannot write {args.out}: its folder does not exist")
        state = average_checkpoints(args.checkpoints)
    except ModelFileError as e:
        print(f"deepflight average: error: {e}", file=sys.stderr)
        return 2
    save_checkpoint(args.out, state)
    steps = ", ".join(str(a["step"]) for a in state["averaged_from"])
    print(f"wrote {args.out}: the mean of {len(args.checkpoints)} networks (steps {steps})")
    return 0
