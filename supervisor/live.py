"""Live changes during a rig run: the ones the rig stages, and every one the units actually applied.

The rig (:mod:`supervisor.rig`: ``supervisor bench`` and ``supervisor demo``) sends every
change of its schedule with its ``apply_at`` sample before the plant starts
(:class:`LiveSchedule`), and waits until the unit holds them all (its state queryable counts
them as ``pending``); the unit then applies each at exactly that sample boundary, in lockstep
and in real time alike, and acks it then. :class:`ChangeLog` listens to the units' acks for the
whole run, so a push or set-point from another shell is seen too, with the sample it was
applied at; the gain set of such a push is fetched from the unit's state queryable at once.
"""
from __future__ import annotations

import queue
import threading
import time

from contract import keys
from contract.messages import Ack

from .link import LinkError, Pending, query_state, send_gainset, send_setpoint


class ChangeLog:
    """Every ack of ``nodes`` during a run (a context manager on an open Zenoh ``session``).

    ``acks[node]`` lists :class:`contract.messages.Ack` in arrival order; ``docs[request]`` is the
    gain-set document of an applied push: the rig's own (:meth:`own`) or, for another
    supervisor's, the one the unit's state query returned with the acked version (absent if the
    unit had moved on before it could be asked).
    """

    def __init__(self, session, nodes):
        self.session, self.nodes = session, list(nodes)
        self.acks = {n: [] for n in self.nodes}
        self.docs: dict = {}
        self.ours: set = set()
        self._lock = threading.Lock()
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._subs = [session.declare_subscriber(keys.ack(n), self._on_ack) for n in self.nodes]
        self._worker = threading.Thread(target=self._work, name="rig-changelog", daemon=True)
        self._worker.start()

    def own(self, request: str, doc: dict | None) -> None:
        """Mark ``request`` as the rig's own (with its gain-set document, if it is one)."""
        with self._lock:
            self.ours.add(request)
            if doc is not None:
                self.docs[request] = doc

    def _on_ack(self, sample) -> None:
        ack = Ack.from_json(bytes(sample.payload.to_bytes()))
        if ack is not None:
            self._queue.put((keys.node_of(str(sample.key_expr)), ack))

    def _work(self) -> None:
        while (item := self._queue.get()) is not None:
            node, ack = item
            with self._lock:
                self.acks[node].append(ack)
                known = ack.request in self.docs
            if ack.ok and ack.kind == "gainset" and not known:
                state = query_state(self.session, node, timeout_s=1.0).get(node) or {}
                if state.get("version") == ack.version and isinstance(state.get("gainset"), dict):
                    with self._lock:
                        self.docs[ack.request] = state["gainset"]

    def applied(self, node: int) -> tuple[list, list]:
        """([(sample, version, document or None)], [(sample, y0)]): what ``node`` acked as applied."""
        with self._lock:
            acks = [a for a in self.acks[node] if a.ok and a.sample is not None]
            sets = [(a.sample, a.version, self.docs.get(a.request)) for a in acks if a.kind == "gainset"]
        return sorted(sets, key=lambda s: s[0]), sorted((a.sample, a.y0) for a in acks if a.kind == "setpoint")

    def external(self, node: int) -> list[dict]:
        """The changes another supervisor made to ``node`` (``changes`` entries, ``external`` true)."""
        with self._lock:
            acks = [a for a in self.acks[node] if a.request not in self.ours]
        return [{"sample": a.sample, "kind": a.kind, "version": a.version if a.kind == "gainset" else None,
                 "y0": a.y0, "ok": a.ok, "applied_at": a.sample if a.ok else None, "reason": a.reason.wire,
                 "message": a.message, "node": node, "external": True} for a in acks]

    def close(self, settle_s: float = 0.3) -> None:
        """Wait ``settle_s`` for acks still on their way, then stop listening (once; later calls do nothing)."""
        if not self._worker.is_alive():
            return
        time.sleep(settle_s)
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        self._subs = []
        self._queue.put(None)
        self._worker.join(5.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class LiveSchedule:
    """``pushes`` [(sample, gain-set doc)] and ``setpoints`` [(sample, y0)] for ``node``, on ``session``.

    ``log`` (a :class:`ChangeLog`) is told which requests are the rig's own; ``key`` signs the
    set-points (the gain sets come signed).
    """

    def __init__(self, node: int, pushes=(), setpoints=(), session=None, log: ChangeLog | None = None,
                 timeout_s: float = 120.0,     # as long as a child's start-up (the test VM is ~20x slower)
                 key: bytes | None = None):
        self.node, self.session, self.log, self.timeout_s, self.key = node, session, log, timeout_s, key
        self.items = sorted([(int(l), "gainset", doc) for l, doc in pushes] +
                            [(int(l), "setpoint", float(y0)) for l, y0 in setpoints], key=lambda t: t[0])
        self.pending: list[tuple[int, str, object, Pending]] = []
        self.acks: dict[int, dict] = {}

    def _state(self):
        return query_state(self.session, self.node, timeout_s=1.0).get(self.node)

    def stage(self) -> None:
        """Wait for the unit, send every item, and return once the unit holds them all."""
        deadline = time.monotonic() + self.timeout_s
        while self._state() is None:
            if time.monotonic() > deadline:
                raise LinkError(f"no unit answered on node {self.node} within {self.timeout_s:g} s (state query)")
        for l, kind, value in self.items:
            if kind == "gainset":
                p = send_gainset(self.session, self.node, value, apply_at=l)
            else:
                p = send_setpoint(self.session, self.node, value, apply_at=l, key=self.key)
            if self.log is not None:
                self.log.own(p.request, value if kind == "gainset" else None)
            self.pending.append((l, kind, value, p))
        while True:
            self._collect()
            st = self._state() or {}
            waiting = len(self.pending) - len(self.acks)
            if st.get("pending", 0) >= waiting:
                return
            if time.monotonic() > deadline:
                raise LinkError(f"node {self.node} holds {st.get('pending', 0)} of {waiting} staged changes "
                                f"after {self.timeout_s:g} s")

    def _collect(self) -> None:
        for i, (_, _, _, p) in enumerate(self.pending):
            if i not in self.acks:
                ack = p.poll()
                if ack is not None:
                    self.acks[i] = ack

    def results(self, timeout_s: float = 5.0) -> list[dict]:
        """One entry per item: sample asked, kind, what, ok, the sample it was applied at, reason."""
        deadline = time.monotonic() + timeout_s
        while len(self.acks) < len(self.pending) and time.monotonic() < deadline:
            self._collect()
            time.sleep(0.01)
        out = []
        for i, (l, kind, value, _) in enumerate(self.pending):
            ack = self.acks.get(i) or {}
            out.append({"sample": l, "kind": kind,
                        "version": value.get("version") if kind == "gainset" else None,
                        "y0": value if kind == "setpoint" else None,
                        "ok": bool(ack.get("ok")), "applied_at": ack.get("sample") if ack.get("ok") else None,
                        "reason": ack.get("reason") if ack else "no ack", "message": ack.get("message"),
                        "node": self.node, "external": False})
        return out

    def close(self) -> None:
        for *_, p in self.pending:
            p.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
