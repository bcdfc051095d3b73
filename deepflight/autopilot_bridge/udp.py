"""The vehicle's UDP endpoint, as PX4 SITL's: one socket, fixed targets, and whoever writes.

PX4 SITL sends to 127.0.0.1:14540 (the offboard API; MAVSDK listens there with
``udpin://0.0.0.0:14540``) and to 127.0.0.1:14550 (ground stations), and answers every
address that writes to it. Here one socket, bound to ``listen_port``, does all of it:
telemetry goes to the fixed targets and to every peer heard within the last
``peer_timeout_s``; replies go to the asker.

Loopback ICMP "port unreachable" (a target with no listener yet) surfaces on Linux as
ConnectionRefusedError on the next socket call; it is ignored, as PX4 ignores it.
"""
from __future__ import annotations

import errno
import socket

from deepflight.common.ports import VEHICLE_PORT


def parse_hostport(text: str, default_host: str = "127.0.0.1"):
    """"HOST:PORT" or "PORT" -> (host, port)."""
    host, _, port = text.rpartition(":")
    port_n = int(port)
    if not 0 < port_n < 65536:
        raise ValueError(f"port {port_n} out of range in {text!r}")
    return (host or default_host), port_n


class UdpLink:
    """A non-blocking UDP socket with the vehicle's send rules."""

    MAX_DATAGRAM = 65535

    def __init__(self, listen_host: str = "0.0.0.0", listen_port: int = VEHICLE_PORT, targets=(), peers=None):
        """``peers`` is a dict addr -> last heard, kept by the protocol; telemetry goes to them too."""
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((listen_host, listen_port))
        self.sock.setblocking(False)
        self.targets = [(socket.gethostbyname(h), p) for h, p in targets]
        self.peers = peers if peers is not None else {}
        self.sent = 0
        self.send_errors = 0

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv_all(self, limit: int = 1000):
        """Every datagram waiting now (at most ``limit``), as (data, addr)."""
        out = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(self.MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                    break
                continue
            out.append((data, addr))
        return out

    def send(self, buf: bytes, addr) -> None:
        try:
            self.sock.sendto(buf, addr)
            self.sent += 1
        except OSError:
            self.send_errors += 1

    def broadcast(self, buf: bytes) -> None:
        seen = set()
        for addr in self.targets:
            seen.add(addr)
            self.send(buf, addr)
        for addr in self.peers:
            if addr not in seen:
                seen.add(addr)
                self.send(buf, addr)

    def close(self) -> None:
        self.sock.close()
