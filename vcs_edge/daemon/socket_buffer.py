"""The receive buffer of the daemon's SocketCAN socket (``bus.receive_buffer_bytes``).

The kernel's default SO_RCVBUF (212,992 B) holds about 278 classic CAN frames: 31 ms of a
saturated 1 Mbit/s bus. A loaded controller PC that does not schedule the daemon for longer than
that drops frames in the kernel, whatever the daemon's own speed. A larger buffer rides through
such a stall.

SO_RCVBUFFORCE (CAP_NET_ADMIN) sets it past ``net.core.rmem_max``; without the capability,
SO_RCVBUF is capped at ``rmem_max``. The kernel doubles the value asked for (its bookkeeping),
and getsockopt reports the doubled value: :func:`size_receive_buffer` returns what was granted,
so that the caller can say so when the cap applied.
"""

from __future__ import annotations

import socket

# Linux's value; Python exposes it only where the headers define it.
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)


def size_receive_buffer(sock: socket.socket, requested: int) -> tuple[int, bool]:
    """Ask for ``requested`` bytes; returns (granted bytes as the kernel reports them, whether
    the request was met, i.e. not capped by ``net.core.rmem_max``)."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, requested)
    except PermissionError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, requested)
    granted = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    return granted, granted >= 2 * requested
