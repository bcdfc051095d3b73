"""The onboard runner alone, for the Jetson's Python 3.6 (installed as /opt/deepflight/src).

deploy.sh puts the runner's import chain here (deepflight/__init__.py, cli.py, common/,
onboard/ and the client side of autopilot_bridge/) and points the venv at it; this file
lets the same tree be pip-installed instead (the Dockerfile does). torch and OpenCV come
from JetPack / NVIDIA's wheel, not from pip.
"""
from setuptools import setup

setup(
    name="deepflight-onboard",
    version="0.1.0",
    description="deepflight onboard runner (camera in, yaw-rate setpoints out over MAVLink)",
    python_requires=">=3.6",
    packages=["deepflight", "deepflight.common", "deepflight.onboard", "deepflight.autopilot_bridge"],
    install_requires=["numpy", "pymavlink", "pyserial"],
    entry_points={"console_scripts": ["deepflight = deepflight.cli:main"]},
)
