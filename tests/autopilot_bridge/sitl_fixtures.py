"""Fixtures for the SITL tests (tests/autopilot_bridge and tests/link import them in their
conftest.py); the helpers they use live in sitl_helpers.py."""
import json

import pytest

from sitl_helpers import Client, Vehicle


@pytest.fixture
def vehicle_factory():
    made = []

    def make(*extra, **kw):
        v = Vehicle(*extra, **kw)
        made.append(v)
        c = Client(v.client_ports[0], v.port)
        v.client = c
        hb = c.recv("HEARTBEAT", timeout=20)
        if hb is None:
            out, err = v.stop()
            raise RuntimeError(f"vehicle did not come up:\n{out}\n{err}")
        return v, c

    yield make
    for v in made:
        v.client.close()
        v.stop()



@pytest.fixture
def empty_scene(tmp_path):
    """A scene file with no obstacles, for `deepflight sitl --obstacles`."""
    path = tmp_path / "empty.json"
    path.write_text(json.dumps({"obstacles": []}))
    return str(path)
