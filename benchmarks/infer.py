"""Batch-1 inference latency of the exported models, one thread, per sensor (issues 4 and 29, "Speed").

For each file `deepflight export` writes: float32 TorchScript, int8 TorchScript under the
qnnpack engine (the ARM target) and under fbgemm (x86), and ONNX under onnxruntime. Each
runs one uint8 observation of the sensor its record names (``modelfile.file_sensor``; the
shape is ``common/sensors.py`` ``observation_shape``: rgb and depth (1, 4, 84, 84), laser
(1, 4, 1081)) at a time after a warm-up; the table gives the median (p50) and 99th
percentile (p99) of the wall time per call, a row per (sensor, file and engine).

    python benchmarks/infer.py models/ [models/laser/ ...] [--iters 1000]
    python benchmarks/infer.py --sensors rgb depth laser [--iters 1000]

``--sensors`` times each sensor's shipped folder, or, for a sensor with none shipped (depth,
for now), a seeded untrained network exported into a temporary folder
(``benchmarks/sensor_models.py``); the lines above the table say which.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from sensor_models import model_dir  # noqa: E402

from deepflight.common.modelfile import FILE_NAMES, INT8, ONNX, TS, ModelFileError, file_sensor  # noqa: E402
from deepflight.common.sensors import SENSORS, observation_shape  # noqa: E402
from deepflight.policy.model_policy import load_model  # noqa: E402

CASES = [  # (label, file, quantized engine)
    ("float32 TorchScript", FILE_NAMES[TS], None),
    ("int8 TorchScript (qnnpack)", FILE_NAMES[INT8], "qnnpack"),
    ("int8 TorchScript (fbgemm)", FILE_NAMES[INT8], "fbgemm"),
    ("ONNX (onnxruntime)", FILE_NAMES[ONNX], None),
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


def time_folder(folder, source, iters, warmup):
    """Print a row per case of the files in ``folder`` (``source``: the row's word for where
    the folder comes from); ModelFileError for a file that does not load."""
    import torch

    for label, name, engine in CASES:
        path = os.path.join(folder, name)
        if name == FILE_NAMES[INT8] and not os.path.exists(path):  # a laser export whose int8 missed its gate
            sensor = file_sensor(os.path.join(folder, FILE_NAMES[TS]))
            print(f"{sensor:<8}{source:<11}{label:<30}{name:<14}{'no such file here':>20}")
            continue
        sensor = file_sensor(path)
        if engine and engine not in torch.backends.quantized.supported_engines:
            print(f"{sensor:<8}{source:<11}{label:<30}{name:<14}{'engine not in this torch build':>20}")
            continue
        run = load_model(path, engine=engine)
        frame = np.random.default_rng(0).integers(0, 256, (1,) + observation_shape(sensor), dtype=np.uint8)
        p50, p99 = latency_ms(run, frame, iters, warmup)
        print(f"{sensor:<8}{source:<11}{label:<30}{name:<14}{p50:>10.3f}{p99:>10.3f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model_dirs", nargs="*", metavar="MODEL_DIR", help="folders from `deepflight export`")
    ap.add_argument("--sensors", nargs="+", choices=SENSORS, default=[], metavar="SENSOR",
                    help="also each of these sensors' model folder (%s): shipped, or untrained and exported here"
                         % ", ".join(SENSORS))
    ap.add_argument("--iters", type=int, default=1000)
    ap.add_argument("--warmup", type=int, default=100)
    args = ap.parse_args()
    if not args.model_dirs and not args.sensors:
        ap.error("give a MODEL_DIR or --sensors")

    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        folders = [(d, "given", "%s (given)" % d) for d in args.model_dirs] + [model_dir(s, tmp) for s in args.sensors]
        print(f"batch 1, one thread, {args.iters} calls after {args.warmup} warm-up; torch {torch.__version__}")
        for _, _, what in folders:
            print(what)
        print(f"{'sensor':<8}{'source':<11}{'model':<30}{'file':<14}{'p50 (ms)':>10}{'p99 (ms)':>10}")
        for folder, source, _ in folders:
            try:
                time_folder(folder, source, args.iters, args.warmup)
            except ModelFileError as e:
                print(f"infer.py: error: {e}", file=sys.stderr)
                return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
