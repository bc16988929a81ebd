"""bus.receive_buffer_bytes on a real kernel socket (the host has no CAN: SO_RCVBUF is the same
SOL_SOCKET option on every socket; the HIL guest checks a CAN_RAW one, test_socketcan.py)."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from vcs_edge.daemon.socket_buffer import SO_RCVBUFFORCE, size_receive_buffer

RMEM_MAX = Path("/proc/sys/net/core/rmem_max")


def test_the_kernel_grants_twice_the_size_asked():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        granted, met = size_receive_buffer(sock, 65536)
        assert (granted, met) == (2 * 65536, True)
        assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) == granted


def test_without_cap_net_admin_rmem_max_caps_it_and_says_so(monkeypatch):
    if not RMEM_MAX.exists():
        pytest.skip("no /proc/sys/net/core/rmem_max")
    rmem_max = int(RMEM_MAX.read_text())
    real_setsockopt = socket.socket.setsockopt

    class Unprivileged(socket.socket):
        def setsockopt(self, level, option, value):  # type: ignore[override]
            if option == SO_RCVBUFFORCE:
                raise PermissionError(1, "Operation not permitted")
            return real_setsockopt(self, level, option, value)

    with Unprivileged(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        granted, met = size_receive_buffer(sock, 4 * rmem_max)
    assert (granted, met) == (2 * rmem_max, False)
