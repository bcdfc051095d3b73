"""The onboard runner alone, for the Jetson's Python 3.6 (installed as /opt/deepflight/src).

deploy.sh puts the packages that fly here (deepflight/common, link, onboard, cli/onboard and
the __init__.py above them: its PACKAGES) and points the venv at it; this file lets the same
tree be pip-installed instead (the Dockerfile does). It packages whatever deploy.sh put in
the tree, so the two cannot disagree. torch and OpenCV come from JetPack / NVIDIA's wheel,
not from pip.
"""
from setuptools import find_packages, setup

setup(
    name="deepflight-onboard",
    version="0.1.0",
    description="deepflight onboard runner (camera in, yaw-rate setpoints out over MAVLink)",
    python_requires=">=3.6",
    packages=find_packages(include=["deepflight", "deepflight.*"]),
    install_requires=["numpy", "pymavlink", "pyserial"],
    entry_points={"console_scripts": ["deepflight = deepflight.cli:main"]},
)
