"""Joining a running Ray cluster (``--ray HOST:PORT``): a head node on loopback that the test
starts with ``ray start --head`` and stops by its process id; bad addresses as one clear line
and exit 2 within seconds; and without --ray, no Ray at all."""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from deepflight.cli import main
from deepflight.harness.sitl_eval import free_tcp_port

CLI = [sys.executable, "-m", "deepflight.cli"]


def _listening(port):
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1):
            return True
    except OSError:
        return False


@pytest.fixture
def head_node():
    """``ray start --head --block`` on 127.0.0.1 (its own temp dir, 2 CPUs): yields its address;
    afterwards SIGTERM to that one process, which stops the node's processes with it."""
    port = free_tcp_port()
    temp = tempfile.mkdtemp(prefix="rayh", dir="/tmp")  # short: Ray's socket paths live under it
    ray_cli = str(Path(sys.executable).with_name("ray"))
    head = subprocess.Popen([ray_cli, "start", "--head", "--block", "--port", str(port), "--node-ip-address",
                             "127.0.0.1", "--num-cpus", "2", "--include-dashboard=false", "--disable-usage-stats",
                             "--object-store-memory", str(120 * 1024 ** 2), "--temp-dir", temp],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not _listening(port):
            assert head.poll() is None and time.monotonic() < deadline, "the head node did not start"
            time.sleep(0.2)
        yield f"127.0.0.1:{port}"
    finally:
        head.send_signal(signal.SIGTERM)
        try:
            head.wait(60)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait()
        shutil.rmtree(temp, ignore_errors=True)
    assert head.returncode is not None and not _listening(port)  # the node is gone with it


def test_eval_joins_a_head_node_on_loopback_with_the_in_process_episodes(head_node, tmp_path, capsys):
    argv = ["eval", "--policy", "random", "--episodes", "4", "--seed", "5", "--no-progress"]
    assert main(argv + ["--json", str(tmp_path / "local.json")]) == 0
    local_out = capsys.readouterr().out
    res = subprocess.run(CLI + argv + ["--json", str(tmp_path / "cluster.json"), "--ray", head_node],
                         capture_output=True, text=True, timeout=120, cwd=str(tmp_path))
    assert res.returncode == 0, res.stderr
    local, joined = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("local", "cluster"))
    assert joined["episodes_detail"] == local["episodes_detail"]
    assert res.stdout.replace("cluster.json", "local.json") == local_out  # the table, and nothing of Ray's
    assert "Traceback" not in res.stderr


SHIPPED = str(Path(__file__).resolve().parents[2] / "models" / "dqn.ts")
NOBODY = "nobody"  # a loopback port where nothing listens, chosen in the test


@pytest.mark.parametrize("command, address, says", [
    (["eval", "--episodes", "1"], NOBODY, "no Ray cluster there"),
    (["eval", "--episodes", "1"], "not-an-address", "not a Ray address"),
    (["sitl-eval", "--episodes", "1", "--model", SHIPPED], NOBODY, "no Ray cluster there"),
    (["train", "--out", "never"], NOBODY, "no Ray cluster there"),
])
def test_a_bad_address_is_one_clear_line_and_exit_2_within_seconds(command, address, says, tmp_path):
    address = f"127.0.0.1:{free_tcp_port()}" if address == NOBODY else address
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    t0 = time.monotonic()
    res = subprocess.run(CLI + command + ["--ray", address], capture_output=True, text=True, timeout=60,
                         cwd=str(tmp_path), env={**os.environ, "TMPDIR": str(tmp)})
    assert time.monotonic() - t0 < 20
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0] and lines[0].startswith(f"deepflight {command[0]}: error:"), \
        res.stderr
    assert not (tmp_path / "never").exists()
    assert not list(tmp.glob("sitl-eval-*"))  # no log folder made for a run that never started


def test_parallel_needs_ray(capsys):
    assert main(["sitl-eval", "--episodes", "1", "--parallel", "2"]) == 2
    assert "--parallel 2: needs --ray" in capsys.readouterr().err


def test_without_ray_nothing_imports_it(tmp_path):
    code = ("import sys\nfrom deepflight.cli import build_parser, main\nbuild_parser()\n"
            "assert main(['eval', '--episodes', '1', '--no-progress']) == 0\n"
            "assert not [m for m in sys.modules if m == 'ray' or m.startswith('ray.')], 'ray was imported'\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         cwd=str(tmp_path))
    assert res.returncode == 0, res.stderr
