"""Batch-1 inference latency of the exported models, one thread (issue 4, "Speed").

For each file `deepflight export` writes: float32 TorchScript, int8 TorchScript under the
qnnpack engine (the ARM target) and under fbgemm (x86), and ONNX under onnxruntime. Each
runs one uint8 (1, 4, 84, 84) observation at a time after a warm-up; the table gives the
median (p50) and 99th percentile (p99) of the wall time per call.

    python benchmarks/infer.py models/ [--iters 1000]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from deepflight.policy.checkpoint import ModelFileError
from deepflight.policy.model_policy import load_model

CASES = [  # (label, file, quantized engine)
    ("float32 TorchScript", "dqn.ts", None),
    ("int8 TorchScript (qnnpack)", "dqn_int8.ts", "qnnpack"),
    ("int8 TorchScript (fbgemm)", "dqn_int8.ts", "fbgemm"),
    ("ONNX (onnxruntime)", "dqn.onnx", None),
]


def latency_ms(run, frame: np.ndarray, iters: int, warmup: int) -> tuple[float, float]:
    for _ in range(warmup):
        run(frame)
    times = np.empty(iters)
    for i in range(iters):
        t0 = time.perf_counter_ns()
        run(frame)
        times[i] = time.perf_counter_ns() - t0
    return float(np.percentile(times, 50) / 1e6), float(np.percentile(times, 99) / 1e6)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model_dir", metavar="MODEL_DIR")
    ap.add_argument("--iters", type=int, default=1000)
    ap.add_argument("--warmup", type=int, default=100)
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    frame = np.random.default_rng(0).integers(0, 256, (1, 4, 84, 84), dtype=np.uint8)
    print(f"batch 1, one thread, {args.iters} calls after {args.warmup} warm-up; torch {torch.__version__}")
    print(f"{'model':<30}{'file':<14}{'p50 (ms)':>10}{'p99 (ms)':>10}")
    for label, name, engine in CASES:
        path = os.path.join(args.model_dir, name)
        if engine and engine not in torch.backends.quantized.supported_engines:
            print(f"{label:<30}{name:<14}{'engine not in this torch build':>20}")
            continue
        try:
            run = load_model(path, engine=engine)
        except ModelFileError as e:
            print(f"infer.py: error: {e}", file=sys.stderr)
            return 2
        p50, p99 = latency_ms(run, frame, args.iters, args.warmup)
        print(f"{label:<30}{name:<14}{p50:>10.3f}{p99:>10.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
