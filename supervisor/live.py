"""Gain sets and set-points staged over Zenoh ahead of the sample that first uses them.

The rig (:mod:`supervisor.rig`: ``supervisor bench`` and ``supervisor demo``) sends every
change with its ``apply_at`` sample before the plant starts, and waits until the unit
holds them all (its state queryable counts them as ``pending``); the unit then applies
each at exactly that sample boundary, in lockstep and in real time alike, and acks it then.
"""
from __future__ import annotations

import time

from contract import keys
from fieldbus.zenoh_session import open_session

from .link import LinkError, Pending, query_state, send_gainset


class LiveSchedule:
    """``pushes`` [(sample, gain-set doc)] and ``setpoints`` [(sample, y0)] for ``node``."""

    def __init__(self, node: int, pushes=(), setpoints=(), zenoh=(None, None), timeout_s: float = 60.0):
        self.node, self.zenoh, self.timeout_s = node, zenoh, timeout_s
        self.items = sorted([(int(l), "gainset", doc) for l, doc in pushes] +
                            [(int(l), "setpoint", float(y0)) for l, y0 in setpoints], key=lambda t: t[0])
        self.session = None
        self.pending: list[tuple[int, str, object, Pending]] = []
        self.acks: dict[int, dict] = {}

    def __enter__(self):
        self.session = open_session(*self.zenoh).__enter__()
        return self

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
                p = Pending(self.session, self.node, "setpoint", keys.setpoint(self.node), {"y0": value}, l)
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
                        "reason": ack.get("reason") if ack else "no ack", "message": ack.get("message")})
        return out

    def close(self) -> None:
        for *_, p in self.pending:
            p.close()
        if self.session is not None:
            s, self.session = self.session, None
            s.__exit__(None, None, None)

    def __exit__(self, *exc):
        self.close()
