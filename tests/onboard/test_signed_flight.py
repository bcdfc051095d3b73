"""The runner's end of MAVLink 2 signing (SPEC §5, issue 11), over real UDP on loopback.

A signed runner flies the signed vehicle; an unsigned runner against a signed vehicle stops
with a clear message and exit 2 instead of flying blind; a signed runner against an unsigned
vehicle hears no autopilot and says why; a bad key file (on the command line or in
onboard.conf) refuses to start before anything is sent.
"""
import os
import socket
import subprocess
import sys
import time

import pytest

from deepflight.link.client import VehicleClient
from deepflight.link.errors import LinkError
from deepflight.link.signing import LinkSigning
from deepflight.common.clock import MonotonicClock
from deepflight.onboard.config import load
from runner_helpers import ROOT, Vehicle, free_udp_port, states

KEY_HEX = "0123456789abcdef" * 4


def _key(tmp_path, name="signing.key", mode=0o600, text=KEY_HEX):
    path = tmp_path / name
    path.write_text(text + "\n")
    os.chmod(path, mode)
    return str(path)


def _no_key_anywhere(*texts):
    for t in texts:
        assert KEY_HEX not in t and KEY_HEX.upper() not in t


@pytest.mark.slow
def test_signed_runner_flies_the_signed_vehicle(flight, models, tmp_path):
    key = _key(tmp_path)
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "3", "--signing-key", key,
               vehicle_args=("--signing-key", key))
    rc, err = f.wait_runner(90)
    assert rc == 0, err
    log = f.log()
    end = [r for r in log if r["type"] == "end"][-1]
    assert end["decisions"] >= 20 and "flight duration" in end["reason"]
    assert end["signing_drops"] == {"unsigned": 0, "bad_signature": 0, "replay": 0}, end["signing_drops"]
    assert "MAVLink 2 signing on" in err and "signing drops: " in err
    time.sleep(0.5)
    vlog = f.vlog()
    flying = [s for s in states(vlog) if s["mode"] == "OFFBOARD" and s["pose"]["z"] > 1.8]
    assert len(flying) >= 20  # it flew under the policy, commanded over the signed link
    assert states(vlog)[-1]["mode"] == "AUTO.LOITER"
    assert not [r for r in vlog if r["type"] == "signing_drops" and (r["unsigned"] or r["bad_signature"])]
    _no_key_anywhere(err, (tmp_path / "runner.jsonl").read_text(), (tmp_path / "vehicle.jsonl").read_text())
    print("signed flight drops: runner", end["signing_drops"], "vehicle",
          [r for r in vlog if r["type"] == "signing_drops"][-1:] or "none")


@pytest.mark.slow
def test_unsigned_runner_against_a_signed_vehicle_stops(flight, models, tmp_path):
    key = _key(tmp_path)
    f = flight(tmp_path, models / "dqn.ts", "--arm", "--takeoff", "--duration", "3",
               vehicle_args=("--signing-key", key))
    rc, err = f.wait_runner(60)
    assert rc == 2, err
    assert "signs its messages" in err and "--signing-key" in err, err
    time.sleep(1.0)
    vlog = f.vlog()
    assert not any(s["armed"] for s in states(vlog))  # never flew blind
    drops = [r for r in vlog if r["type"] == "signing_drops"]
    assert drops and drops[-1]["unsigned"] >= 1  # the runner's unsigned heartbeat, dropped
    print("unsigned runner: vehicle drops", drops[-1])


@pytest.mark.slow
def test_signed_runner_against_an_unsigned_vehicle_hears_nothing(tmp_path):
    v = Vehicle(speed=2.0)
    signing = LinkSigning(bytes.fromhex(KEY_HEX), time.time, link_id=1)
    link = VehicleClient("udpin:127.0.0.1:%d" % v.client_ports[0], MonotonicClock(), signing=signing)
    try:
        with pytest.raises(LinkError) as e:
            link.connection.wait_autopilot(3.0)
        assert "dropped for their signature" in str(e.value) and "unsigned" in str(e.value)
        assert link.connection.signing_drops()["unsigned"] >= 1
        print("unsigned vehicle: runner drops", link.connection.signing_drops())
    finally:
        link.close()
        v.stop()


def _listening():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    return s


def _received(sock, seconds):
    got = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            got.append(sock.recv(65535))
        except socket.timeout:
            pass
    return got


@pytest.mark.parametrize("bad", ["missing", "group_readable", "malformed", "config_mode"])
def test_fly_refuses_a_bad_key_before_sending_anything(models, tmp_path, bad):
    sink = _listening()
    args = ["--model", str(models / "dqn.ts"), "--mavlink", "udpout:127.0.0.1:%d" % sink.getsockname()[1],
            "--camera", "udp:127.0.0.1:%d" % free_udp_port(), "--arm", "--takeoff"]
    if bad == "missing":
        args += ["--signing-key", str(tmp_path / "nope.key")]
    elif bad == "group_readable":
        args += ["--signing-key", _key(tmp_path, mode=0o640)]
    elif bad == "malformed":
        args += ["--signing-key", _key(tmp_path, text=KEY_HEX[:-2] + "xy")]
    else:
        _key(tmp_path, mode=0o604)
        conf = tmp_path / "onboard.conf"
        conf.write_text("[vehicle]\nsigning_key = signing.key\n[model]\npath = %s\n" % (models / "dqn.ts"))
        args += ["--config", str(conf)]
    try:
        res = subprocess.run([sys.executable, "-m", "deepflight.cli", "fly"] + args, capture_output=True,
                             text=True, timeout=120, cwd=str(ROOT))
        assert res.returncode == 2, res.stderr
        assert "refusing to start: signing key" in res.stderr and "Traceback" not in res.stderr, res.stderr
        assert {"missing": "cannot open it", "group_readable": "mode 0640", "malformed": "64 hexadecimal",
                "config_mode": "mode 0604"}[bad] in res.stderr
        _no_key_anywhere(res.stderr, res.stdout)
        assert _received(sink, 0.3) == []  # nothing was sent to the autopilot link
    finally:
        sink.close()


def test_config_signing_key_is_a_path_beside_the_file(tmp_path):
    (tmp_path / "m.ts").write_bytes(b"x")
    conf = tmp_path / "onboard.conf"
    conf.write_text("[vehicle]\nsigning_key = keys/signing.key\n[model]\npath = m.ts\n")
    assert load(str(conf)).signing_key == str(tmp_path / "keys" / "signing.key")
    conf.write_text("[vehicle]\nsigning_key =\n[model]\npath = m.ts\n")
    assert load(str(conf)).signing_key is None
