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

# The packages that fly: deploy.sh's PACKAGES, with the __init__.py above them (a test compares
# them; .dockerignore keeps __pycache__ out).
COPY deepflight/__init__.py /opt/deepflight/src/deepflight/
COPY deepflight/common /opt/deepflight/src/deepflight/common/
COPY deepflight/link /opt/deepflight/src/deepflight/link/
COPY deepflight/onboard /opt/deepflight/src/deepflight/onboard/
COPY deepflight/cli/__init__.py deepflight/cli/__main__.py /opt/deepflight/src/deepflight/cli/
COPY deepflight/cli/onboard /opt/deepflight/src/deepflight/cli/onboard/
COPY deployment/jetson/setup.py /opt/deepflight/src/
COPY models/dqn.ts models/dqn_int8.ts models/dqn.onnx models/export.json /opt/deepflight/models/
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
