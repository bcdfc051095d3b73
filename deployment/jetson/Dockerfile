# The onboard runner in a container on the Jetson TX2 (JetPack 4.6 = L4T R32.7), the
# alternative to deploy.sh's service. NVIDIA's L4T PyTorch image brings Python 3.6, torch
# 1.10 with CUDA; the runner's files are the ones deploy.sh installs, its config the same
# onboard.conf (mount yours over the default). Build on the TX2 from the repository root:
#
#   docker build -f deployment/jetson/Dockerfile -t deepflight-onboard .
#   docker run --runtime nvidia --network host --restart on-failure:5 \
#       --device /dev/ttyTHS2 --device /dev/video0 -v /tmp/argus_socket:/tmp/argus_socket \
#       -v /etc/deepflight/onboard.conf:/etc/deepflight/onboard.conf:ro deepflight-onboard
#   docker run --runtime nvidia ... deepflight-onboard onboard-check
FROM nvcr.io/nvidia/l4t-pytorch:r32.7.1-pth1.10-py3

# The vehicle link's dependencies; pin them with --build-arg PIP_PACKAGES="pymavlink==X pyserial==Y".
ARG PIP_PACKAGES="pymavlink pyserial"

# OpenCV: the image's own where it has one, else Ubuntu 18.04's (with GStreamer; the CSI
# camera's nvarguscamerasrc comes from the host through the NVIDIA runtime).
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# hadolint ignore=DL3008
RUN python3 -c "import cv2" 2>/dev/null \
    || (apt-get update && apt-get install -y --no-install-recommends python3-opencv && rm -rf /var/lib/apt/lists/*)
# hadolint ignore=DL3013
RUN python3 -m pip install --no-cache-dir ${PIP_PACKAGES}

# The runner's import chain: the same files as deploy.sh's SOURCES (a test compares them).
COPY deepflight/__init__.py deepflight/cli.py /opt/deepflight/src/deepflight/
COPY deepflight/common/__init__.py deepflight/common/actions.py deepflight/common/angles.py \
     deepflight/common/clock.py deepflight/common/modelfile.py deepflight/common/observation.py deepflight/common/ports.py \
     deepflight/common/preprocess.py \
     /opt/deepflight/src/deepflight/common/
COPY deepflight/autopilot_bridge/__init__.py deepflight/autopilot_bridge/camera_stream.py \
     deepflight/autopilot_bridge/client.py deepflight/autopilot_bridge/frames.py \
     deepflight/autopilot_bridge/px4_modes.py deepflight/autopilot_bridge/signing.py \
     /opt/deepflight/src/deepflight/autopilot_bridge/
COPY deepflight/onboard/__init__.py deepflight/onboard/camera.py deepflight/onboard/check_cli.py \
     deepflight/onboard/config.py deepflight/onboard/fly_cli.py deepflight/onboard/frame_record.py \
     deepflight/onboard/inference.py \
     deepflight/onboard/runner.py deepflight/onboard/safety.py deepflight/onboard/stacker.py \
     /opt/deepflight/src/deepflight/onboard/
COPY deployment/jetson/setup.py /opt/deepflight/src/
COPY models/dqn.ts models/dqn_int8.ts models/dqn.onnx /opt/deepflight/models/
COPY deployment/jetson/build_trt_engine.sh deployment/jetson/onnx_float_input.py /opt/deepflight/bin/
COPY deployment/jetson/onboard.conf /etc/deepflight/onboard.conf

RUN useradd --system --user-group --home-dir /opt/deepflight --no-create-home --shell /usr/sbin/nologin \
        --groups dialout,video deepflight \
    && install -d -m 0750 -o deepflight -g deepflight /var/log/deepflight

ENV PYTHONPATH=/opt/deepflight/src PYTHONUNBUFFERED=1 OMP_NUM_THREADS=1
WORKDIR /opt/deepflight
# By name, so the user's groups (dialout, video: the serial port and cameras) apply.
# hadolint ignore=DL3066
USER deepflight
# The systemd unit's command: deepflight fly --config /etc/deepflight/onboard.conf.
ENTRYPOINT ["python3", "-m", "deepflight.cli"]
CMD ["fly", "--config", "/etc/deepflight/onboard.conf"]
