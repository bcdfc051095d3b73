"""The loopback ports the SITL tests and ``sitl-eval`` hand to processes that bind them later."""
import socket

from deepflight.harness import sitl_eval


def test_picked_ports_lie_below_the_kernels_ephemeral_range_and_do_not_repeat_soon():
    low = sitl_eval._ephemeral_low()
    ports = [sitl_eval.free_udp_port() for _ in range(1024)]
    assert len(set(ports)) == 1024  # none handed out twice among a process's last 1 024
    if low - sitl_eval.PICK_FROM_PORT >= 1000:  # a socket bound to port 0 can never be given one of these
        assert all(sitl_eval.PICK_FROM_PORT <= p < low for p in ports), (low, ports)


def test_a_port_another_socket_holds_is_not_picked(monkeypatch):
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.bind(("127.0.0.1", 0))
    try:
        taken = held.getsockname()[1]
        draws = iter([taken] + [taken - k for k in range(1, 50)])

        class Draws:  # the pick's random draws: first the held port, then its neighbours
            def randrange(self, lo, hi):
                return next(draws)

        monkeypatch.setattr(sitl_eval, "_ephemeral_low", lambda: 32768)
        monkeypatch.setattr(sitl_eval.random, "Random", Draws)
        monkeypatch.setattr(sitl_eval, "PICK_FROM_PORT", 1024)
        picked = sitl_eval.free_udp_port()
        assert picked != taken and taken - 50 < picked < taken, (taken, picked)
    finally:
        held.close()


def test_tcp_ports_are_picked_the_same_way():
    port = sitl_eval.free_tcp_port()
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))  # free for a TCP listener, as Ray's head or mavsdk_server needs
        s.listen()


def test_the_ephemeral_range_is_read_from_the_kernel_or_assumed(tmp_path):
    path = tmp_path / "ip_local_port_range"
    path.write_text("40000\t60999\n")
    assert sitl_eval._ephemeral_low(str(path)) == 40000
    assert sitl_eval._ephemeral_low(str(tmp_path / "missing")) == 49152
