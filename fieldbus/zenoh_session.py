"""How every process of this project opens Zenoh: loopback TCP only, never multicast.

The default arrangement (no configuration file) is a self-organising peer mesh on
the loopback interface:

* every process (unit or supervisor) is a ``peer`` that tries to **listen** on the
  well-known endpoint ``tcp/127.0.0.1:PORT`` (default 7447), and this one listener is
  allowed to fail (``#exit_on_failure=false``) when another process holds the port;
* every process also listens on an **ephemeral** ``tcp/127.0.0.1:0`` endpoint, and
  **connects** to ``tcp/127.0.0.1:PORT`` with retries (re-dialled whenever the link
  drops, every <= 1 s);
* **gossip** scouting (multicast off) tells each newcomer the ephemeral endpoints of the
  peers the port holder knows, and ``peer`` autoconnect dials them, so every pair of
  processes ends up with a direct link. That matters: in ``peer_to_peer`` routing a
  peer does not forward for others, so a full mesh is needed.

So the first process takes the port, the others join through it, and when the holder
dies the rest stay linked directly; the next process to start takes the free port and
the survivors re-dial it. ``tests/test_cli_push.py`` runs that experiment with processes.

A user's own ``--zenoh-config FILE`` (Zenoh's JSON5) is used as it is: only a warning
is printed when it leaves multicast scouting on. ``zenoh`` is imported inside the
functions, so a process that never opens a session does not pay for it.
"""
from __future__ import annotations

import errno
import json
import os
import re
import socket
import sys
import time

DEFAULT_PORT = 7447
PORT_ENV = "MODAL_PID_ZENOH_PORT"   # overrides DEFAULT_PORT for every process that inherits it
LEASE_MS = 3000             # a frozen peer is dropped after this (a killed one at once: its socket closes)
OPEN_TIMEOUT_MS = 1000      # give up a handshake with something on the port that does not speak Zenoh


class ZenohLinkError(OSError):
    """Zenoh cannot be used as configured (one-line message saying what to do)."""


def default_port() -> int:
    """``$MODAL_PID_ZENOH_PORT`` if set (so a test run or a second installation keeps off 7447), else 7447."""
    text = os.environ.get(PORT_ENV)
    if not text:
        return DEFAULT_PORT
    try:
        return check_port(int(text))
    except ValueError:
        raise ZenohLinkError(f"${PORT_ENV}: expected a port number 1..65535, found {text!r}") from None


def check_port(port) -> int:
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise ZenohLinkError(f"zenoh port: expected an integer 1..65535, found {port!r}")
    return port


def default_config(port: int = DEFAULT_PORT, listen: bool = True) -> dict:
    """The default peer configuration (a dict of Zenoh's JSON5 keys), loopback only.

    Parameters
    ----------
    port : int
        The well-known port every process tries to listen on and connects to.
    listen : bool
        Whether to try to hold the well-known port (False: ephemeral listener only,
        a process that can never become the meeting point).
    """
    well_known = f"tcp/127.0.0.1:{check_port(port)}"
    listen_eps = ([well_known + "#exit_on_failure=false"] if listen else []) + ["tcp/127.0.0.1:0"]
    return {
        "mode": "peer",
        "listen": {"endpoints": listen_eps, "timeout_ms": 0, "exit_on_failure": True},
        "connect": {"endpoints": [well_known], "timeout_ms": 0, "exit_on_failure": False,
                    "retry": {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}},
        "scouting": {"delay": 100, "multicast": {"enabled": False},
                     "gossip": {"enabled": True, "multihop": False}},
        "transport": {"unicast": {"open_timeout": OPEN_TIMEOUT_MS}, "link": {"tx": {"lease": LEASE_MS}}},
    }


def config_json5(config: dict) -> str:
    """A config dict of this module as JSON5 text (plain JSON is valid JSON5)."""
    return json.dumps(config, indent=2) + "\n"


def short(exc) -> str:
    """A Zenoh error as one line, without the Rust source locations."""
    text = str(exc).splitlines()[0] if str(exc).strip() else type(exc).__name__
    text = re.sub(r"\s+at /\S+?\.rs:\d+\.?", "", text)
    return text.strip().rstrip(".")[:240]


def load_config(config_path=None, port=None, listen: bool = True):
    """A ``zenoh.Config``: the user's file (warned about if multicast is on) or :func:`default_config`."""
    import zenoh
    if config_path is not None:
        if port is not None:
            print(f"warning: --zenoh-port {port} ignored: {config_path} gives the endpoints", file=sys.stderr)
        if not os.path.isfile(config_path):
            raise ZenohLinkError(f"zenoh config {config_path}: expected a JSON5 file, found none")
        try:
            conf = zenoh.Config.from_file(str(config_path))
        except zenoh.ZError as exc:
            raise ZenohLinkError(f"zenoh config {config_path}: {short(exc)}") from None
        if multicast_enabled(conf):
            print(f"warning: {config_path} leaves Zenoh multicast scouting on (this machine is loopback only: "
                  "set scouting/multicast/enabled = false)", file=sys.stderr)
        return conf
    return zenoh.Config.from_json5(json.dumps(default_config(default_port() if port is None else port, listen)))


def multicast_enabled(conf) -> bool:
    """Whether a ``zenoh.Config`` scouts by multicast (unset means Zenoh's default: on)."""
    try:
        return json.loads(conf.get_json("scouting/multicast/enabled")) is not False
    except Exception:          # an unreadable key: be conservative and warn
        return True


def _port_busy(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind(("127.0.0.1", port))
        return False
    except OSError as exc:
        return exc.errno == errno.EADDRINUSE
    finally:
        s.close()


def _linked_via(session, port: int) -> bool:
    suffix = f":{port}"
    return any(str(l.dst).endswith(suffix) or str(l.src).endswith(suffix) for l in session.info.links())


def open_session(config_path=None, port=None, listen: bool = True, strict: bool = False):
    """Open a ``zenoh.Session`` (use it as a context manager: ``with open_session() as s:``).

    Parameters
    ----------
    config_path : str or None
        Zenoh's own JSON5 file, used as it is; None: :func:`default_config`.
    port : int or None
        The well-known loopback port of the default arrangement (default 7447).
    listen : bool
        Default arrangement only: try to hold the well-known port.
    strict : bool
        Default arrangement only: raise (instead of warning on stderr) when the port is
        held by something that does not answer Zenoh.

    Raises
    ------
    ZenohLinkError
        The file cannot be read, or Zenoh cannot open (the message says what to do).
    """
    import zenoh
    conf = load_config(config_path, port, listen)
    port = default_port() if port is None else port
    busy = config_path is None and _port_busy(port)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        if config_path is not None:
            raise ZenohLinkError(f"zenoh: cannot open a session with {config_path} ({short(exc)}); check that "
                                 "what it connects to is up (a client needs its router: supervisor router)") from None
        raise ZenohLinkError(f"zenoh: cannot open a session on tcp/127.0.0.1:{port} ({short(exc)}); free the port or "
                             "choose another with --zenoh-port N (the same on every process), or pass --zenoh-config "
                             "FILE") from None
    if busy:
        deadline = time.monotonic() + 0.5
        while not _linked_via(session, port) and time.monotonic() < deadline:
            time.sleep(0.01)
        if not _linked_via(session, port):
            msg = (f"tcp/127.0.0.1:{port} is held by a program that does not answer Zenoh (another service, or a "
                   "stopped process): stop it, or use --zenoh-port N on every unit and supervisor")
            if strict:
                session.close()
                raise ZenohLinkError(msg)
            print(f"warning: {msg}", file=sys.stderr)
    return session


def router_config(listen: list[str]) -> dict:
    """A Zenoh **router** (one per site or cell): listens on ``listen``, never scouts by multicast.

    Units and supervisors reach each other through it as clients (:func:`client_config`), so
    a unit needs no route to the supervisor's host, only to the router.
    """
    if not listen:
        raise ZenohLinkError("zenoh router: expected at least one listen endpoint (e.g. tcp/127.0.0.1:7447), found none")
    for ep in listen:
        if not re.fullmatch(r"tcp/[0-9A-Za-z.:\[\]-]+:\d{1,5}", ep):
            raise ZenohLinkError(f"zenoh endpoint: expected tcp/HOST:PORT, found {ep!r}")
    return {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": LEASE_MS}}},
    }


def client_config(connect: list[str]) -> dict:
    """A unit's or supervisor's config for a site with a router: a client of the routers in ``connect``.

    The client re-dials a lost router every <= 1 s and resumes its declarations when it comes back.
    """
    router_config(connect)           # same endpoint checks
    return {
        "mode": "client",
        "connect": {"endpoints": list(connect), "timeout_ms": 0, "exit_on_failure": False,
                    "retry": {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": LEASE_MS}}},
    }


def open_config(config: dict):
    """Open a session from a config dict of this module (router or client)."""
    import zenoh
    try:
        return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
    except zenoh.ZError as exc:
        raise ZenohLinkError(f"zenoh: cannot open a {config.get('mode')} session ({short(exc)})") from None
