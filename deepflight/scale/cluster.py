"""Ray plumbing every ``--ray`` command shares: the option, a quiet start or join, one clear
error for a bad address, and model files carried to whichever node runs a task.

``--ray`` alone starts a local Ray on this machine (``ray.init(address="local")``: a fresh
one, never a stale cluster a crashed ``ray start`` left behind); ``--ray HOST:PORT`` joins the
cluster whose head was started with ``ray start --head --port PORT`` (``ray://HOST:PORT``: through
Ray Client; ``auto``: the address in ``RAY_ADDRESS`` or the one ``ray start`` recorded on this
machine). Ray itself waits for minutes on an address nobody answers, so an address is first
tried with a plain TCP connection (a few seconds at most), and a port that answers but is not
Ray gets :data:`JOIN_TIMEOUT_S` before the command gives up with one line and exit 2.

Ray's own output stays out of the commands' tables: no dashboard, worker output not forwarded
to the driver (``log_to_driver=False``), Ray's Python and C++ loggers at ERROR. What a task
prints goes to Ray's log files (``/tmp/ray/session_latest/logs``).
"""
from __future__ import annotations

import hashlib
import logging
import os
import socket
import sys
import tempfile
import threading
from contextlib import contextmanager

LOCAL = "local"  # the value of a bare --ray
CONNECT_TIMEOUT_S = 3.0  # the TCP check of an address
JOIN_TIMEOUT_S = 20.0  # a port that accepts TCP but never answers as a Ray head (joining takes about 2 s)
RECORDED_ADDRESS = "/tmp/ray/ray_current_cluster"  # where `ray start --head` writes the head's address


class RayError(ValueError):
    """Ray is missing, or the address is bad: the command reports it in one line, exit 2."""


def parse_address(address: str) -> tuple:
    """``(host, port)`` of ``HOST:PORT`` or ``ray://HOST:PORT``; ``auto`` resolved as Ray does."""
    if address == "auto":
        address = os.environ.get("RAY_ADDRESS", "").strip()
        if not address and os.path.isfile(RECORDED_ADDRESS):
            with open(RECORDED_ADDRESS) as f:
                address = f.read().strip()
        if not address or address == "auto":
            raise RayError("--ray auto: no running Ray cluster recorded on this machine (start one with "
                           "`ray start --head`, or give its HOST:PORT)")
    text = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise RayError(f"--ray {address}: not a Ray address (HOST:PORT, ray://HOST:PORT or auto)")
    return host.strip("[]"), int(port)


def check_reachable(address: str) -> None:
    """RayError in at most CONNECT_TIMEOUT_S when nothing accepts a connection at the address."""
    host, port = parse_address(address)
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as e:
        why = e.strerror or type(e).__name__.replace("Error", " error").lower() or str(e)
        raise RayError(f"--ray {address}: no Ray cluster there ({why}); start one with "
                       f"`ray start --head --port {port}`") from None


def _quiet() -> dict:
    return dict(include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)


def connect(address: str, num_cpus: int | None = None, command: str = "deepflight",
            object_store_memory: int | None = None) -> bool:
    """Start (``address`` LOCAL) or join Ray; True if this call did (and so should shut it down).

    ``num_cpus`` and ``object_store_memory`` (bytes) size a local Ray (default: Ray's, all
    cores and 30 % of memory).

    A Ray already initialised in this process (a test's, or the trial a sweep runs in) is used
    as it is. Raises RayError for a missing Ray or a bad address.
    """
    try:
        import ray
    except ImportError:
        raise RayError("--ray needs Ray, which is not installed: pip install -e '.[ray]'") from None
    if ray.is_initialized():
        return False
    if address == LOCAL:
        ray.init(address="local", num_cpus=num_cpus, object_store_memory=object_store_memory, **_quiet())
        return True
    check_reachable(address)
    joined = threading.Event()

    def give_up():
        if not joined.wait(JOIN_TIMEOUT_S):
            print(f"{command}: error: --ray {address}: something listens there, but no Ray head answered "
                  f"within {JOIN_TIMEOUT_S:.0f} s", file=sys.stderr, flush=True)
            os._exit(2)  # ray.init is stuck in Ray's C++ client; nothing else would end it

    threading.Thread(target=give_up, daemon=True).start()
    try:
        ray.init(address=address if address != "auto" else "%s:%d" % parse_address(address), **_quiet())
    except Exception as e:  # a version mismatch, a refused token: Ray's first line says which
        raise RayError(f"--ray {address}: {str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__}") \
            from None
    finally:
        joined.set()
    return True


@contextmanager
def ray_session(address: str, num_cpus: int | None = None, command: str = "deepflight"):
    """``with ray_session(args.ray):`` Ray is up inside, and shut down after if it was started here."""
    started = connect(address, num_cpus, command)
    try:
        yield
    finally:
        if started:
            import ray

            ray.shutdown()


def cluster_cpus() -> int:
    """The CPUs of the Ray cluster this process is connected to."""
    import ray

    return max(1, int(ray.cluster_resources().get("CPU", 1)))


class ShippedFile:
    """A file's bytes, carried to whichever node runs a task and written there once.

    A cluster's workers do not see the driver's disk, so a model file travels with the task
    (the object store holds one copy) and :meth:`path` writes it under the node's temp folder,
    in a folder named by the content's hash, with its own file name (formats are told by
    content and by name). Writes are atomic, so tasks on one node can race for it. The file's
    entry of the export.json beside it (its sha256, which the runner checks) travels with it and
    is written beside it, so the copy passes the runner's check exactly when the original does.
    """

    def __init__(self, path: str):
        import json

        from deepflight.common.modelfile import MANIFEST_FILE

        self.name = os.path.basename(path)
        with open(path, "rb") as f:
            self.data = f.read()
        self.digest = hashlib.sha256(self.data).hexdigest()[:16]
        self.source = os.path.abspath(path)
        self.manifest = None  # this file's export.json entry, when there is one
        manifest = os.path.join(os.path.dirname(self.source), MANIFEST_FILE)
        try:
            with open(manifest) as f:
                entry = json.load(f).get(self.name)
            self.manifest = entry if isinstance(entry, dict) else None
        except (OSError, ValueError, AttributeError):
            pass

    def path(self) -> str:
        folder = os.path.join(tempfile.gettempdir(), "deepflight-ray", self.digest)
        target = os.path.join(folder, self.name)
        if not os.path.isfile(target):
            os.makedirs(folder, exist_ok=True)
            tmp = f"{target}.tmp{os.getpid()}"
            with open(tmp, "wb") as f:
                f.write(self.data)
            os.replace(tmp, target)
        if self.manifest is not None:
            import json

            from deepflight.common.modelfile import MANIFEST_FILE

            manifest = os.path.join(folder, MANIFEST_FILE)
            tmp = f"{manifest}.tmp{os.getpid()}"
            with open(tmp, "w") as f:
                json.dump({self.name: self.manifest}, f)
            os.replace(tmp, manifest)
        return target
