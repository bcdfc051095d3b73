"""``deepflight sweep SWEEP.yaml``: a training sweep on Ray Tune (see :mod:`deepflight.scale.sweep`)."""
from __future__ import annotations

import argparse
import os
import signal
import sys

from deepflight.cli.options import add_ray_option


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SWEEP.yaml", help="the sweep: preset, shared settings, search space, seeds, "
                   "early stopping (sweeps/example.yaml is one)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="the sweep's folder: OUT/trials/TRIAL_ID per trial, OUT/tune (Tune's state), "
                        "OUT/sweep.json (default: runs/sweeps/NAME); run again on the same OUT to resume")
    add_ray_option(p, "the trials (they always run on Ray: without --ray, a local one)")


def main(args) -> int:
    from deepflight.scale.cluster import LOCAL, RayError, ray_session
    from deepflight.scale.sweep import SweepError, format_table, load_spec, run

    try:
        spec = load_spec(args.spec)
        out = os.path.abspath(args.out or os.path.join("runs", "sweeps", spec.name))
        with ray_session(args.ray or LOCAL, command="deepflight sweep"):
            # SIGTERM ends the sweep as Ctrl-C does: Tune saves its state (it takes SIGUSR1 so too)
            before = signal.signal(signal.SIGTERM, lambda *_: os.kill(os.getpid(), signal.SIGUSR1))
            try:
                ranked, finished = run(spec, out)
            finally:
                signal.signal(signal.SIGTERM, before)
    except (SweepError, RayError) as e:
        print(f"deepflight sweep: error: {e}", file=sys.stderr)
        return 2
    print(format_table(ranked))
    print(f"wrote {os.path.join(out, 'sweep.json')}")
    if not finished:
        print(f"deepflight sweep: interrupted; the same command again resumes it from {out}", file=sys.stderr)
        return 130
    return 0
