"""The one loopback port picker of the tests (``--zenoh-port``, ``$MODAL_PID_ZENOH_PORT``).

Every use hands a *fixed* port to other processes: the project's default Zenoh arrangement
(:func:`fieldbus.zenoh_session.default_config`) has every process try to listen on the
well-known ``tcp/127.0.0.1:PORT`` and connect to it, so the port must be known before any
process starts, and Zenoh's Python API has no way to read back the port of a ``:0``
listener (``session.info`` lists links, not listeners). So the port cannot simply be
"chosen by the OS and read back".

The old way, binding port 0, reading the port and releasing it, races: the OS hands the
same port out again to the next ``bind(0)`` or outgoing connection on the machine (every
Zenoh session here also listens on ``tcp/127.0.0.1:0`` and dials out), often before the
child binds it. :func:`free_port` therefore picks from *below* the kernel's ephemeral range
(``/proc/sys/net/ipv4/ip_local_port_range``), which the OS never hands out by itself, at
random, never the same one twice in a process, and only a port nothing is bound to now.
The residual race is another program choosing the same explicit port in the moment
between this check and the child's bind: rare (a random pick out of thousands, and only
programs that name explicit ports compete), and it shows up as a loud failure to open
Zenoh, not a silent wrong result. That is acceptable for tests.
"""
from __future__ import annotations

import random
import socket

LOWEST = 20000
DEFAULT_EPHEMERAL_START = 32768
AVOID = {7447}                      # Zenoh's default port: never touched by the tests
_given: set[int] = set()
_rng = random.Random()


def ephemeral_start() -> int:
    """The first port of the kernel's ephemeral range (32768 when it cannot be read)."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as fh:
            return int(fh.read().split()[0])
    except (OSError, ValueError, IndexError):
        return DEFAULT_EPHEMERAL_START


def _bindable(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port() -> int:
    """A loopback TCP port that nothing is bound to, outside the ephemeral range, not given out before."""
    top = ephemeral_start()
    lo, hi = (LOWEST, top - 1) if top - 1 > LOWEST + 1000 else (10000, 19999)
    for _ in range(200):
        port = _rng.randint(lo, hi)
        if port not in _given and port not in AVOID and _bindable(port):
            _given.add(port)
            return port
    raise RuntimeError(f"free_port: expected a free loopback port in {lo}..{hi}, found none in 200 tries")
