"""MAVLink 2 signing on the vehicle's end (SPEC §5, issue 11).

The key file's checks; the guard around pymavlink's signature check; and over real UDP
(loopback) against ``deepflight sitl --signing-key``: a client signed with the key is
answered; an unsigned one, one signed with another key, and one replaying a captured signed
command get no answer and change nothing, and the vehicle's run log counts each kind of drop.
"""
import json
import os
import socket
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as M

from deepflight.link.signing import LinkSigning, SigningKeyError, is_signed, load_key
from sitl_helpers import Client, Vehicle, free_udp_port

KEY_HEX = "3f" * 8 + "a1b2c3d4e5f60718" * 3  # 64 hex characters
OTHER_HEX = "55" * 32
ACCEPTED = 0


def write_key(path, text=KEY_HEX, mode=0o600):
    path.write_text(text + "\n")
    os.chmod(path, mode)
    return str(path)


# -- the key file ------------------------------------------------------------------------
def test_load_key_reads_64_hex_characters(tmp_path):
    assert load_key(write_key(tmp_path / "k")) == bytes.fromhex(KEY_HEX)
    assert load_key(write_key(tmp_path / "upper", KEY_HEX.upper(), 0o400)) == bytes.fromhex(KEY_HEX)


@pytest.mark.parametrize("text,mode,words", [
    (KEY_HEX, 0o644, "mode 0644 lets group or others read it"),
    (KEY_HEX, 0o640, "mode 0640"),
    (KEY_HEX, 0o604, "mode 0604"),
    (KEY_HEX[:-1], 0o600, "64 hexadecimal characters"),
    (KEY_HEX + "0", 0o600, "64 hexadecimal characters"),
    ("zz" * 32, 0o600, "64 hexadecimal characters"),
    ("", 0o600, "64 hexadecimal characters"),
    (KEY_HEX[:32] + " " + KEY_HEX[32:], 0o600, "64 hexadecimal characters"),
])
def test_bad_key_files_are_refused_without_showing_the_key(tmp_path, text, mode, words):
    path = write_key(tmp_path / "k", text, mode)
    with pytest.raises(SigningKeyError) as e:
        load_key(path)
    assert words in str(e.value) and path in str(e.value)
    assert KEY_HEX not in str(e.value) and (not text or text not in str(e.value))


def test_missing_key_file_and_a_directory(tmp_path):
    with pytest.raises(SigningKeyError, match="cannot open it"):
        load_key(str(tmp_path / "nope"))
    d = tmp_path / "dir"
    d.mkdir(mode=0o700)
    with pytest.raises(SigningKeyError, match="not a regular file"):
        load_key(str(d))


# -- the guard around pymavlink's check ----------------------------------------------------
def _pair(key_tx, key_rx):
    """A signing sender (link id 3) and a signing receiver, both at the same wall time."""
    tx, rx = M.MAVLink(None, 255, 190), M.MAVLink(None, 0, 0)
    rx.robust_parsing = True
    LinkSigning(key_tx, lambda: 1.7e9, link_id=3).attach(tx)
    rs = LinkSigning(key_rx, lambda: 1.7e9)
    rs.attach(rx)
    return tx, rx, rs


def _decode(rx, rs, buf):
    out = rx.parse_buffer(buf) or []
    return [(m.get_type(), rs.classify(m) if m.get_type() == "BAD_DATA" else None) for m in out]


def test_a_forged_far_future_timestamp_does_not_block_the_genuine_stream():
    """pymavlink records a stream's timestamp before it checks the signature; the guard undoes
    that for a forgery, so the genuine sender's next message is still accepted."""
    key, other = bytes.fromhex(KEY_HEX), bytes.fromhex(OTHER_HEX)
    tx, rx, rs = _pair(key, key)
    good = tx.heartbeat_encode(6, 8, 0, 0, 0).pack(tx)
    assert _decode(rx, rs, good) == [("HEARTBEAT", None)]
    forger = M.MAVLink(None, 255, 190)  # same system, component and link id as the genuine one
    LinkSigning(other, lambda: 1.7e9 + 1e6, link_id=3).attach(forger)
    forged = forger.heartbeat_encode(6, 8, 0, 0, 0).pack(forger)
    assert _decode(rx, rs, forged) == [("BAD_DATA", "bad_signature")]
    again = tx.heartbeat_encode(6, 8, 0, 0, 0).pack(tx)
    assert _decode(rx, rs, again) == [("HEARTBEAT", None)]
    assert _decode(rx, rs, good) == [("BAD_DATA", "replay")]  # the first one, once more
    unsigned = M.MAVLink(None, 255, 190).heartbeat_encode(6, 8, 0, 0, 0).pack(M.MAVLink(None, 255, 190))
    assert _decode(rx, rs, unsigned) == [("BAD_DATA", "unsigned")]
    assert rs.drops == {"unsigned": 1, "bad_signature": 1, "replay": 1}
    # a CRC error is bad data, not a signing drop
    broken = bytearray(tx.heartbeat_encode(6, 8, 0, 0, 0).pack(tx))
    broken[12] ^= 0xFF
    assert _decode(rx, rs, bytes(broken)) == [("BAD_DATA", None)]
    assert repr(rs).count(KEY_HEX) == 0 and "drops" in repr(rs)


def test_outgoing_timestamps_follow_the_wall_clock():
    now = [1.7e9]
    mav = M.MAVLink(None, 1, 1)
    s = LinkSigning(bytes.fromhex(KEY_HEX), lambda: now[0])
    s.attach(mav)
    t0 = s.state.timestamp
    assert t0 == int((1.7e9 - 1420070400) * 1e5)
    mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav)
    assert s.state.timestamp == t0 + 1  # pymavlink: +1 a message
    now[0] += 10.0
    s.refresh()
    assert s.state.timestamp == t0 + 10 * 100000


# -- over UDP against deepflight sitl -----------------------------------------------------
def _signed_client(port, vehicle_port, key_hex, link_id, sysid=255):
    c = Client(port, vehicle_port, sysid=sysid)
    c.conn.setup_signing(bytes.fromhex(key_hex), sign_outgoing=True, link_id=link_id)  # pymavlink's own
    return c


def _silent(sock, seconds):
    """Everything ``sock`` receives within ``seconds`` (the attacker's view)."""
    sock.settimeout(0.05)
    got = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            got.append(sock.recvfrom(65535)[0])
        except socket.timeout:
            pass
    return got


def _attacker():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


@pytest.mark.slow
def test_signed_vehicle_answers_only_the_key(tmp_path):
    key = write_key(tmp_path / "signing.key")
    log = tmp_path / "vehicle.jsonl"
    v = Vehicle("--signing-key", key, log=log)
    good = attackers = None
    try:
        good = _signed_client(v.client_ports[0], v.port, KEY_HEX, link_id=7)
        hb = good.recv("HEARTBEAT", timeout=20)
        assert hb is not None and is_signed(hb) and hb.get_signed()  # signed, and checked against the key
        # answered (RTL on the ground is refused)
        assert good.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result != ACCEPTED

        def vehicle_state():
            good.drain()
            hb = good.recv("HEARTBEAT", timeout=5)
            good.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
            p = good.recv("PARAM_VALUE", timeout=5, cond=lambda m: m.param_id == "MIS_TAKEOFF_ALT")
            return hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, hb.custom_mode, p.param_value

        before = vehicle_state()
        assert before[0] == 0
        # A captured signed command: the genuine client arms and disarms.
        arm = good.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(good.mav)
        good.conn.write(arm)
        assert good.recv("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM).result == ACCEPTED
        assert good.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == ACCEPTED
        assert vehicle_state() == before

        unsigned = M.MAVLink(None, 255, 190)
        wrong = M.MAVLink(None, 255, 190)
        LinkSigning(bytes.fromhex(OTHER_HEX), time.time, link_id=7).attach(wrong)
        attackers = {"unsigned": (_attacker(), unsigned), "wrong_key": (_attacker(), wrong)}
        for name, (sock, mav) in attackers.items():
            for msg in (mav.heartbeat_encode(6, 8, 0, 0, 0),
                        mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
                        mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 9.0, M.MAV_PARAM_TYPE_REAL32),
                        mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 6, 0, 0, 0, 0)):
                for _ in range(3):
                    sock.sendto(msg.pack(mav), ("127.0.0.1", v.port))
        replayer = _attacker()
        for _ in range(3):
            replayer.sendto(arm, ("127.0.0.1", v.port))  # from elsewhere
        good.conn.write(arm)  # and from the genuine address
        for name, (sock, _) in attackers.items():
            assert _silent(sock, 1.5) == [], name  # no answer, no telemetry
        assert _silent(replayer, 0.5) == []
        assert vehicle_state() == before  # still disarmed, same mode, same parameter
        assert good.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result != ACCEPTED  # the genuine client is still answered
    finally:
        for s in (attackers or {}).values():
            s[0].close()
        if good is not None:
            good.close()
        out, err = v.stop()
    text = log.read_text()
    assert KEY_HEX not in text and KEY_HEX not in out + err and KEY_HEX.upper() not in text
    recs = [json.loads(line) for line in text.splitlines()]
    drops = [r for r in recs if r["type"] == "signing_drops"]
    assert drops, "no signing_drops record"
    last = drops[-1]
    # 4 kinds x 3 from each attacker (UDP on loopback may lose a few under load: bounds, not equality)
    assert 6 <= last["unsigned"] <= 12 and 6 <= last["bad_signature"] <= 12 and 2 <= last["replay"] <= 4, last
    stamps = [r["t_s"] for r in drops]
    assert len(drops) <= 3 + (max(stamps) - min(stamps)) * 2  # at most once a wall second (sim at 4x)
    assert "signing drops: " in err
    print("vehicle signing drops:", {k: last[k] for k in ("unsigned", "bad_signature", "replay")})


@pytest.mark.parametrize("bad", ["missing", "mode", "short"])
def test_sitl_refuses_a_bad_key_before_sending_anything(tmp_path, bad):
    target = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target.bind(("127.0.0.1", 0))
    path = tmp_path / "signing.key"
    if bad == "mode":
        write_key(path, mode=0o644)
    elif bad == "short":
        write_key(path, KEY_HEX[:40])
    try:
        res = subprocess.run([sys.executable, "-m", "deepflight.cli", "sitl", "--signing-key", str(path),
                              "--listen", f"127.0.0.1:{free_udp_port()}", "--target",
                              f"127.0.0.1:{target.getsockname()[1]}", "--camera-rate", "0"],
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, res.stderr
        assert res.stderr.startswith("deepflight sitl: error: signing key") and "Traceback" not in res.stderr
        assert {"missing": "cannot open it", "mode": "mode 0644", "short": "64 hexadecimal"}[bad] in res.stderr
        assert KEY_HEX[:40] not in res.stderr + res.stdout
        assert _silent(target, 0.3) == []  # nothing was sent
    finally:
        target.close()
