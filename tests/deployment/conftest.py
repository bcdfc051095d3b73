"""Fixtures for the deployment tests: deploy.sh's --root install (the exported models come from tests/conftest.py)."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from deploy_helpers import deploy  # noqa: E402


@pytest.fixture(scope="module")
def installed(models, tmp_path_factory):
    """A whole install into a local tree: (root dir, deploy.sh's output)."""
    root = tmp_path_factory.mktemp("jetson-root") / "root"
    res = deploy("--root", root, "--models", models)
    return root, res.stdout

