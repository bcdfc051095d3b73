#!/usr/bin/env bash
# Build the TensorRT FP16 engine the runner's trt backend flies, on the device itself
# (an engine belongs to one GPU and one TensorRT version: build it on the TX2).
#
#   build_trt_engine.sh [MODELS_DIR] [--dry-run]     (default /opt/deepflight/models)
#
# Reads MODELS_DIR/dqn.onnx, writes MODELS_DIR/dqn_fp16.engine with trtexec (JetPack puts it
# at /usr/src/tensorrt/bin/trtexec). TensorRT 8.2 takes no uint8 input, so the ONNX is first
# copied with a float32 input (onnx_float_input.py, needs `pip install onnx`); the engine
# takes the same 0..255 pixel values as floats, batch 1, FP16 inside, float32 in and out.
# Then: [model] path = MODELS_DIR/dqn_fp16.engine, backend = trt in onboard.conf.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
MODELS=/opt/deepflight/models
DRY_RUN=0
for arg in "$@"; do
    case "$arg" in
        --dry-run) DRY_RUN=1 ;;
        -h | --help)
            sed -n '2,11p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'
            exit 0
            ;;
        -*)
            echo "build_trt_engine.sh: unknown option $arg" >&2
            exit 2
            ;;
        *) MODELS="$arg" ;;
    esac
done

TRTEXEC="${TRTEXEC:-$(command -v trtexec || echo /usr/src/tensorrt/bin/trtexec)}"
PYTHON="${PYTHON:-python3}"
ONNX="$MODELS/dqn.onnx"
FLOAT_ONNX="$MODELS/dqn_float_input.onnx"
ENGINE="$MODELS/dqn_fp16.engine"

[[ -f $ONNX ]] || { echo "build_trt_engine.sh: no $ONNX (deploy.sh installs it)" >&2; exit 1; }
if [[ $DRY_RUN == 0 && ! -x $TRTEXEC ]]; then
    echo "build_trt_engine.sh: no trtexec at $TRTEXEC (JetPack's TensorRT: apt-get install tensorrt)" >&2
    exit 1
fi

run() {
    echo "+ $*"
    if [[ $DRY_RUN == 0 ]]; then
        "$@"
    fi
}

if [[ $DRY_RUN == 0 ]]; then
    INPUT="$("$PYTHON" "$HERE/onnx_float_input.py" "$ONNX" "$FLOAT_ONNX")"
else
    echo "+ $PYTHON $HERE/onnx_float_input.py $ONNX $FLOAT_ONNX"
    INPUT=frames
fi
SHAPE="$INPUT:1x4x84x84"
run "$TRTEXEC" --onnx="$FLOAT_ONNX" --fp16 --minShapes="$SHAPE" --optShapes="$SHAPE" --maxShapes="$SHAPE" \
    --workspace=256 --saveEngine="$ENGINE"
echo "engine: $ENGINE (check it: deepflight onboard-check --backends trt)"
