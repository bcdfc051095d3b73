"""Helpers for the deployment tests (a module of its own: `conftest` names collide across folders)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
JETSON = ROOT / "deployment" / "jetson"
sys.path.insert(0, str(ROOT / "tests" / "autopilot_bridge"))  # sitl_helpers


def deploy(*args, check=True):
    res = subprocess.run(["bash", str(JETSON / "deploy.sh")] + [str(a) for a in args], capture_output=True,
                         text=True, cwd=str(ROOT))
    if check:
        assert res.returncode == 0, res.stdout + res.stderr
    return res


def ensure_tool(name, package):
    """The tool's path; installs the Debian package if it is missing and we can; else skips."""
    path = shutil.which(name)
    if path:
        return path
    if shutil.which("apt-get") and os.geteuid() == 0:
        subprocess.run(["apt-get", "install", "-y", "-q", package], capture_output=True, timeout=300)
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("%s is not installed and could not be installed (apt-get install %s)" % (name, package))
