"""The supervisor's end of the Zenoh link: push gain sets, set-points and modes, read state and telemetry.

A push publishes ``{"request", "apply_at", "gainset"}`` on the node's gain-set key and
waits for the ack carrying the same request id; a control push (set-point or mode,
:func:`send_control`) is signed with the HMAC key and carries the node and ``issued_ms``
(:func:`issue_ms`), which the unit's replay floor checks. the unit acks ``ok: true`` only once
its loop applied the set at a sample boundary. Before publishing it waits (bounded)
until the unit's subscriber is matched, so a push from a process that has just opened
its session is not lost. Pushes and acks are built and read with :mod:`contract.messages`;
an ack reaches the caller as the dict of :meth:`contract.messages.Ack.to_dict` plus
``latency_s`` (seconds from the put to the ack). Zenoh notices a crashed peer only when
its lease runs out (a killed process at once, a frozen one after the lease), so
:class:`TelemetryCache` ages telemetry itself: ``age_s`` says how stale each unit is.
Keys: ``contract.keys``.
"""
from __future__ import annotations

import collections
import json
import os
import queue
import threading
import time

from contract import keys
from contract.messages import Ack, encode_push, new_request, setpoint_body, sign_push
from fieldbus.zenoh_session import DEFAULT_PORT, PORT_ENV, ZenohLinkError, default_port


def no_unit_hint(node: int) -> str:
    """What to check when no unit answered: its node, and the Zenoh settings (the default port in force here)."""
    try:
        port = default_port()
    except ZenohLinkError:
        port = DEFAULT_PORT
    origin = f" from ${PORT_ENV}" if os.environ.get(PORT_ENV) else ""
    return (f"check that local-unit runs with --node {node} and the same Zenoh settings "
            f"(--zenoh-port / --zenoh-config; default tcp/127.0.0.1:{port}{origin})")


class LinkError(OSError):
    """No unit answered (one-line message saying what to check)."""


def open_view(config_path=None, port=None):
    """A session for looking at the units (``status``, ``watch``).

    With the default arrangement this is a **client** of whatever holds the well-known port:
    that peer routes for its clients, so the view sees every unit the holder sees, including
    one that froze (its liveliness token stays until its lease runs out, while its telemetry
    and state query go silent: ``stale``). A new *peer* session would learn a frozen unit only
    from the unit itself, which no longer answers. Nobody on the port, or a holder that does
    not answer (a stopped process): the usual peer session, which says so.
    """
    from fieldbus.zenoh_session import (ZenohLinkError, client_config, default_port, open_config,
                                        open_session)
    if config_path is None:
        config = client_config([f"tcp/127.0.0.1:{default_port() if port is None else port}"])
        config["connect"]["exit_on_failure"] = True
        config["transport"]["unicast"] = {"open_timeout": 1000}
        try:
            return open_config(config)
        except ZenohLinkError:
            pass
    return open_session(config_path, port, strict=True)


def _loads(sample):
    try:
        return json.loads(bytes(sample.payload.to_bytes()))
    except (ValueError, UnicodeDecodeError):
        return None


def _undeclare(entity) -> None:
    """Undeclare a Zenoh entity if there is one; a session already closing is not an error."""
    if entity is not None:
        try:
            entity.undeclare()
        except Exception:
            pass


class Pending:
    """One request sent and its ack to come (:meth:`wait`, a dict: see the module's text); close it when done.

    Raises
    ------
    contract.messages.MessageError
        ``apply_at`` or the body is not what the unit would accept (nothing is declared then).
    LinkError
        Nothing subscribes to ``key`` within ``match_timeout_s``.
    """

    def __init__(self, session, node: int, kind: str, key: str, body: dict, apply_at=None, match_timeout_s=5.0):
        self.node, self.kind, self.request = node, kind, new_request()
        payload = encode_push(self.request, apply_at, body)
        self._acks: queue.Queue = queue.Queue()
        self._sub = session.declare_subscriber(keys.ack(node), self._on_ack)
        self._pub = session.declare_publisher(key)
        try:
            deadline = time.monotonic() + match_timeout_s
            while not self._pub.matching_status.matching:
                if time.monotonic() >= deadline:
                    raise LinkError(f"no unit answered on node {node}: nothing subscribes to {key} after "
                                    f"{match_timeout_s:g} s; " + no_unit_hint(node))
                time.sleep(0.005)
            self.sent_at = time.monotonic()
            self._pub.put(payload)
        except BaseException:
            self.close()
            raise

    def _on_ack(self, sample) -> None:
        now, ack = time.monotonic(), Ack.from_json(bytes(sample.payload.to_bytes()))
        if ack is not None and ack.request == self.request:
            self._acks.put(self.result(ack, now))

    def result(self, ack: Ack, now: float) -> dict:
        """What :meth:`wait` returns for ``ack``: its JSON object plus ``latency_s`` (put to ``now``)."""
        return dict(ack.to_dict(), latency_s=now - self.sent_at)

    def poll(self):
        """The ack if it has come, else None."""
        try:
            return self._acks.get_nowait()
        except queue.Empty:
            return None

    def wait(self, timeout_s: float):
        """The ack, or None after ``timeout_s``."""
        try:
            return self._acks.get(timeout=max(0.0, timeout_s))
        except queue.Empty:
            return None

    def close(self) -> None:
        for entity in (getattr(self, "_pub", None), getattr(self, "_sub", None)):
            _undeclare(entity)
        self._pub = self._sub = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def send_gainset(session, node: int, doc: dict, apply_at=None, match_timeout_s: float = 5.0) -> Pending:
    """Publish a gain-set push and return its :class:`Pending` ack (the caller closes it)."""
    return Pending(session, node, "gainset", keys.gainset(node), {"gainset": doc}, apply_at, match_timeout_s)


_CONTROL_KEYS = {"setpoint": keys.setpoint, "mode": keys.mode}
_issued = [0]
_issued_lock = threading.Lock()


def issue_ms(wall_clock_s=time.time) -> int:
    """The UTC clock in ms, above every value this process issued before (a control push's ``issued_ms``)."""
    with _issued_lock:
        _issued[0] = max(int(wall_clock_s() * 1000), _issued[0] + 1)
        return _issued[0]


def send_control(session, node: int, kind: str, body: dict, key: bytes | None = None, apply_at=None,
                 match_timeout_s: float = 5.0) -> Pending:
    """Publish a control push of ``kind`` (``"setpoint"`` or ``"mode"``), signed with ``key`` (None: unsigned).

    ``body`` carries ``node`` and ``issued_ms`` (:func:`contract.messages.setpoint_body`,
    :func:`contract.messages.mode_body`); :func:`contract.messages.sign_push` signs it with
    ``apply_at``. Returns its :class:`Pending` ack (the caller closes it).
    """
    if key is not None:
        body = sign_push(body, apply_at, key)
    return Pending(session, node, kind, _CONTROL_KEYS[kind](node), body, apply_at, match_timeout_s)


def send_setpoint(session, node: int, y0: float, apply_at=None, key: bytes | None = None,
                  match_timeout_s: float = 5.0) -> Pending:
    """Publish a set-point push (signed with ``key``) and return its :class:`Pending` ack (the caller closes it)."""
    return send_control(session, node, "setpoint", setpoint_body(node, y0, issue_ms()), key, apply_at,
                        match_timeout_s)


def finish(p: Pending, deadline: float, session, confirm=None) -> dict:
    """Wait for ``p``'s ack until ``deadline`` (monotonic s), close ``p``, and return the ack.

    ``confirm(state)``: when no ack came, the unit's state query may show the push applied
    all the same (its ack lost), and the ack is made from it.

    Raises
    ------
    LinkError
        No ack by ``deadline`` (and none confirmed).
    """
    with p:
        ack = p.wait(deadline - time.monotonic())
    if ack is not None:
        return ack
    if confirm is not None:       # the ack may be lost, not the push: ask the unit what it runs
        state = query_state(session, p.node, timeout_s=1.0).get(p.node)
        if state is not None and confirm(state):
            ack = Ack(p.request, p.kind, True, state.get("version"), message="ack lost; confirmed by the state query")
            return p.result(ack, time.monotonic())
    raise LinkError(f"no unit answered on node {p.node}: no ack for request {p.request} within the timeout; "
                    "is its loop running (samples arriving)? " + no_unit_hint(p.node))


def push(session, node: int, doc: dict, apply_at=None, timeout_s: float = 5.0) -> dict:
    """Push ``doc`` to ``node`` and return its ack (``ok`` True once applied; False with ``reason``).

    Raises
    ------
    LinkError
        Nothing subscribes to the node's gain-set key, or no ack within ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    p = send_gainset(session, node, doc, apply_at, timeout_s)
    return finish(p, deadline, session, lambda st: st.get("version") == doc.get("version"))


def set_setpoint(session, node: int, y0: float, apply_at=None, timeout_s: float = 5.0,
                 key: bytes | None = None) -> dict:
    """Send a set-point (engineering units, signed with ``key``; None: unsigned) and return its ack.

    ``ok`` True once applied; a unit with a key refuses an unsigned one (``signature``).
    """
    deadline = time.monotonic() + timeout_s
    return finish(send_setpoint(session, node, y0, apply_at, key, timeout_s), deadline, session)


def query_state(session, node="*", timeout_s: float = 1.0) -> dict:
    """``{node: state}`` from the units' state queryables (``node`` a number or ``"*"``)."""
    out = {}
    for reply in session.get(keys.state(node), timeout=timeout_s):
        if reply.ok is not None:
            st = _loads(reply.ok)
            if isinstance(st, dict) and isinstance(st.get("node"), int):
                out[st["node"]] = st
    return out


def units_alive(session, timeout_s: float = 1.0) -> set:
    """The nodes whose liveliness token is present now."""
    out = set()
    for reply in session.liveliness().get(keys.ALL_ALIVE, timeout=timeout_s):
        if reply.ok is not None:
            try:
                out.add(keys.node_of(str(reply.ok.key_expr)))
            except ValueError:
                pass
    return out


class AliveWatcher:
    """Liveliness tokens followed as they come and go: ``alive`` (set) and ``events`` [(t, node, bool)]."""

    def __init__(self, session, clock=time.monotonic):
        self.alive, self.events, self.clock = set(), [], clock
        self._sub = session.liveliness().declare_subscriber(keys.ALL_ALIVE, self._on, history=True)

    def _on(self, sample) -> None:
        try:
            node = keys.node_of(str(sample.key_expr))
        except ValueError:
            return
        up = str(sample.kind).endswith("PUT")
        (self.alive.add if up else self.alive.discard)(node)
        self.events.append((self.clock(), node, up))

    def close(self) -> None:
        _undeclare(self._sub)
        self._sub = None


class TelemetryCache:
    """The newest telemetry of each unit, when it came, and a short y/u history for plots.

    Parameters
    ----------
    session : zenoh.Session
    node : int or "*"
    history : int
        Points of (sample, y, u) kept per node.
    clock : callable
        Monotonic seconds (injectable for tests).
    """

    def __init__(self, session, node="*", history: int = 120, clock=time.monotonic):
        self.clock, self.latest, self.received = clock, {}, {}
        self.history = collections.defaultdict(lambda: collections.deque(maxlen=history))
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(keys.telemetry(node), self._on) if session is not None else None

    def _on(self, sample) -> None:
        self.add(_loads(sample))

    def add(self, tel) -> None:
        """Record one telemetry payload (what the subscriber does; public for tests)."""
        if not isinstance(tel, dict) or not isinstance(tel.get("node"), int):
            return
        with self._lock:
            n = tel["node"]
            self.latest[n], self.received[n] = tel, self.clock()
            self.history[n].append((tel.get("sample"), tel.get("y"), tel.get("u")))

    def nodes(self) -> list:
        with self._lock:
            return sorted(self.latest)

    def age_s(self, node: int, now: float | None = None):
        """Seconds since the newest telemetry of ``node`` arrived (None: none yet)."""
        with self._lock:
            t = self.received.get(node)
        return None if t is None else (self.clock() if now is None else now) - t

    def series(self, node: int) -> list:
        with self._lock:
            return list(self.history.get(node, ()))

    def close(self) -> None:
        _undeclare(self._sub)
        self._sub = None
