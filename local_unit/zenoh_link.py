"""The local unit's end of the supervisor link (Zenoh): pushes in, acks and telemetry out.

Zenoh callbacks never touch the loop: a valid gain set or set-point is only *staged*
(``unit.stage``) and the loop applies it at a sample boundary; an invalid one is
answered at once with ``ok: false`` and its reason. One link thread ("pump") drains
``unit.acks`` (an ``ok: true`` ack goes out only after the loop applied the item, and
after the store was written), publishes telemetry from ``unit.records`` at most every
``telemetry_period_s`` and sends the queued rejections. Keys: ``contract.keys``.
"""
from __future__ import annotations

import collections
import contextlib
import json
import math
import re
import sys
import threading
import time

from contract import gainset, keys
from contract.errors import GainSetError
from fieldbus.zenoh_session import open_session
from fieldbus.keyfile import read_key_file

from .store import Store, startup_gainset
from .unit import Staged

REQUEST_RE = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")
_SALVAGE_RE = re.compile(rb'"request"\s*:\s*"([A-Za-z0-9_.:-]{1,64})"')
_LOOP_REASONS = (("for node", "node"), ("not newer", "replay"), ("converter scaling", "io"))


class Rejected(Exception):
    """A push the link refuses before staging it (``reason`` is a short code)."""

    def __init__(self, reason: str, message: str, request: str | None = None):
        super().__init__(message)
        self.reason, self.request = reason, request


def decode_envelope(raw: bytes, kind: str) -> tuple[str | None, dict]:
    """``(request, envelope)`` of a push payload; raise :class:`Rejected` (``malformed``) if it is not one.

    The request id is recovered even from a truncated payload, so its sender gets the ack.
    """
    m = _SALVAGE_RE.search(raw[:4096])
    salvaged = m.group(1).decode("ascii") if m else None
    try:
        env = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise Rejected("malformed", f"{kind}: expected a JSON envelope, found invalid JSON ({exc})"[:200],
                       salvaged) from None
    if not isinstance(env, dict):
        raise Rejected("malformed", f"{kind}: expected a JSON object envelope, found {type(env).__name__}", salvaged)
    req = env.get("request")
    if not isinstance(req, str) or not REQUEST_RE.match(req):
        raise Rejected("malformed", f"{kind}: expected a 'request' id (1-64 of [A-Za-z0-9_.:-]), found {req!r}"[:200])
    at = env.get("apply_at")
    if at is not None and (isinstance(at, bool) or not isinstance(at, int) or at < 0):
        raise Rejected("malformed", f"{kind}: expected 'apply_at' a sample number >= 0 or null, found {at!r}"[:200],
                       req)
    return req, env


def _loop_reason(message: str) -> str:
    return next((code for text, code in _LOOP_REASONS if text in message), "rejected")


class ZenohLink:
    """Serve one :class:`~local_unit.unit.Unit` on an open Zenoh session (a context manager).

    Parameters
    ----------
    unit : local_unit.unit.Unit
    session : zenoh.Session
        Opened by the caller (see :func:`fieldbus.zenoh_session.open_session`), not closed here.
    key : bytes or None
        HMAC key: when set, only signed gain sets are accepted.
    store : Store or None
        Where an applied gain set is persisted before its ack goes out.
    telemetry_period_s : float
        Shortest interval between telemetry messages.
    log : file or None
        Where rejections are reported (one line each; default stderr).
    """

    def __init__(self, unit, session, key: bytes | None = None, store: Store | None = None,
                 telemetry_period_s: float = 0.1, log=None):
        if not telemetry_period_s > 0:
            raise ValueError(f"telemetry_period_s: expected seconds > 0, found {telemetry_period_s!r}")
        self.unit, self.session, self.key, self.store = unit, session, key, store
        self.node = unit.node
        self.period = float(telemetry_period_s)
        self.log = log or sys.stderr
        self.pending: dict[str, tuple] = {}        # request -> (kind, GainSet or None)
        self.counts = collections.Counter()        # accepted / rejected / acked / telemetry
        self._lock = threading.Lock()
        self._out = collections.deque()            # ack payloads waiting for the pump
        self._wake, self._stop = threading.Event(), threading.Event()
        self._last_pub, self._last_sample, self._seen_sample, self._sample_time = 0.0, None, None, None
        self._decls = []
        self._closed = False
        try:
            self._ack_pub = self._declare(session.declare_publisher(keys.ack(self.node)))
            self._tel_pub = self._declare(session.declare_publisher(keys.telemetry(self.node)))
            self._declare(session.declare_subscriber(keys.gainset(self.node), self._on_gainset))
            self._declare(session.declare_subscriber(keys.setpoint(self.node), self._on_setpoint))
            self._declare(session.declare_queryable(keys.state(self.node), self._on_query))
            self._declare(session.liveliness().declare_token(keys.alive(self.node)))
        except Exception:
            self.close()
            raise
        self._thread = threading.Thread(target=self._pump, name=f"zenoh-link-{self.node}", daemon=True)
        self._thread.start()

    def _declare(self, entity):
        self._decls.append(entity)
        return entity

    # -- Zenoh callbacks (Zenoh's threads): validate, then stage or reject ----------------
    def _on_gainset(self, sample) -> None:
        raw, request = bytes(sample.payload.to_bytes()), None
        try:
            request, env = decode_envelope(raw, "gainset")
            with self._lock:
                if request in self.pending:
                    raise Rejected("malformed", f"gainset: request {request} is already pending")
                staged = [v.version for k, v in self.pending.values() if k == "gainset"]
                active = max([self.unit.gs.version] + staged)
                try:
                    gs = gainset.parse(env.get("gainset"), node=self.node, key=self.key, active_version=active)
                except GainSetError as exc:
                    raise Rejected(exc.reason, str(exc)) from None
                cur = self.unit.gs
                if (gs.adc_bits, gs.adc_zero, gs.dac_bits, gs.dac_zero) != (cur.adc_bits, cur.adc_zero,
                                                                          cur.dac_bits, cur.dac_zero):
                    raise Rejected("io", "gain set: converter scaling differs from the running set (expected adc "
                                         f"{cur.adc_bits} bits zero {cur.adc_zero}, dac {cur.dac_bits} bits zero "
                                         f"{cur.dac_zero})")
                self._check_late(env.get("apply_at"))
                self.pending[request] = ("gainset", gs)
            self.counts["accepted"] += 1
            self.unit.stage(Staged("gainset", gs, env.get("apply_at"), request))
            self._wake.set()                      # the pump polls fast while anything is pending
        except Rejected as exc:
            self._reject(request or exc.request, "gainset", exc.reason, str(exc))

    def _on_setpoint(self, sample) -> None:
        raw, request = bytes(sample.payload.to_bytes()), None
        try:
            request, env = decode_envelope(raw, "setpoint")
            y0 = env.get("y0")
            if isinstance(y0, bool) or not isinstance(y0, (int, float)) or not math.isfinite(y0):
                raise Rejected("malformed", f"setpoint: expected a finite number 'y0', found {y0!r}"[:200])
            gs = self.unit.gs
            lo, hi = -gs.adc_zero * gs.y_lsb, ((1 << gs.adc_bits) - 1 - gs.adc_zero) * gs.y_lsb
            if not lo <= y0 <= hi:
                raise Rejected("range", f"setpoint: expected y0 in the ADC span [{lo:.6g}, {hi:.6g}], found {y0!r}")
            with self._lock:
                if request in self.pending:
                    raise Rejected("malformed", f"setpoint: request {request} is already pending")
                self._check_late(env.get("apply_at"))
                self.pending[request] = ("setpoint", None)
            self.unit.stage(Staged("setpoint", float(y0), env.get("apply_at"), request))
            self._wake.set()
        except Rejected as exc:
            self._reject(request or exc.request, "setpoint", exc.reason, str(exc))

    def _check_late(self, apply_at) -> None:
        if apply_at is not None and apply_at <= self.unit.last_sample:
            raise Rejected("late", f"apply_at {apply_at} has passed (last sample {self.unit.last_sample})")

    def _reject(self, request, kind: str, reason: str, message: str) -> None:
        if kind == "gainset":
            self.unit.count_rejected()
        self.counts["rejected"] += 1
        print(f"local-unit: node {self.node}: rejected {kind} (request {request}): {reason}: {message}",
              file=self.log, flush=True)
        self._out.append(self._ack(request, kind, False, None, reason, message, None))
        self._wake.set()

    def _on_query(self, query) -> None:
        try:
            query.reply(keys.state(self.node), json.dumps(self.state(), allow_nan=False))
        except Exception as exc:     # a closing session: nothing to answer to
            print(f"local-unit: node {self.node}: state query not answered ({exc})", file=self.log)

    # -- payloads -------------------------------------------------------------------------
    def _ack(self, request, kind, ok, version, reason, message, sample, **extra) -> dict:
        return dict({"request": request, "kind": kind, "ok": ok, "version": version, "reason": reason,
                     "message": message, "sample": sample}, **extra)

    def state(self) -> dict:
        """The state-queryable answer: active gain set, mode, last sample, faults."""
        u, gs = self.unit, self.unit.gs
        return {"node": self.node, "version": gs.version, "gainset": gs.doc, "mode": u.mode, "sample": u.last_sample,
                "y0": u.y0, "faults": {k: v for k, v in dict(u.faults).items() if v},
                "pending": len(self.pending), "sample_time_unix_s": self._sample_time, "time_unix_s": time.time()}

    def _telemetry(self, rec) -> dict:
        gs = self.unit.gs
        y = None if rec.adc is None else (rec.adc - gs.adc_zero) * gs.y_lsb
        return {"node": self.node, "sample": rec.sample, "y0": rec.y0, "y": y, "u": (rec.dac - gs.dac_zero) * gs.u_lsb,
                "adc": rec.adc, "dac": rec.dac, "mode": rec.mode, "version": rec.version,
                "faults": {k: v for k, v in rec.faults.items() if v}, "time_unix_s": time.time()}

    # -- the pump thread ------------------------------------------------------------------
    def _pump(self) -> None:
        while not self._stop.is_set():
            try:
                self._drain_acks()
                while self._out:
                    self._ack_pub.put(json.dumps(self._out.popleft()))
                    self.counts["acked"] += 1
                self._publish_telemetry()
            except Exception as exc:           # never die: report and go on
                if self._stop.is_set():
                    break
                print(f"local-unit: node {self.node}: link error ({exc})", file=self.log, flush=True)
            self._wake.wait(0.001 if self.pending else min(0.02, self.period))
            self._wake.clear()

    def _drain_acks(self) -> None:
        acks = self.unit.acks
        while acks:
            token, ok, value, l = acks.popleft()
            with self._lock:
                entry = self.pending.pop(token, None)
            if entry is None:
                continue
            kind, gs = entry
            if kind == "setpoint":
                self._out.append(self._ack(token, kind, ok, self.unit.gs.version, None, None, l, y0=value))
            elif ok:
                stored = self._save(gs)
                self._out.append(self._ack(token, kind, True, value, None, None, l, stored=stored))
            else:
                reason = _loop_reason(str(value))
                print(f"local-unit: node {self.node}: rejected gainset (request {token}) at sample {l}: "
                      f"{reason}: {value}", file=self.log, flush=True)
                self._out.append(self._ack(token, kind, False, None, reason, str(value), l))

    def _save(self, gs):
        if self.store is None:
            return None
        try:
            self.store.save(gs.doc)
            return True
        except OSError as exc:
            print(f"local-unit: node {self.node}: store {self.store.path} not written ({exc.strerror})",
                  file=self.log, flush=True)
            return False

    def _publish_telemetry(self) -> None:
        try:
            rec = self.unit.records[-1]
        except IndexError:
            return
        now = time.monotonic()
        if rec.sample != self._seen_sample:
            self._seen_sample, self._sample_time = rec.sample, time.time()
        if rec.sample != self._last_sample and now - self._last_pub >= self.period:
            self._last_pub, self._last_sample = now, rec.sample
            self._tel_pub.put(json.dumps(self._telemetry(rec), allow_nan=False))
            self.counts["telemetry"] += 1

    # -- lifetime -------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the pump and undeclare everything (safe to call twice; the session stays open)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._wake.set()
        thread = getattr(self, "_thread", None)
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)
        for entity in reversed(self._decls):
            with contextlib.suppress(Exception):
                entity.undeclare()
        self._decls.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@contextlib.contextmanager
def open_link(unit, *, config_path=None, port=None, key: bytes | None = None, store_path=None,
              telemetry_period_s: float = 0.1):
    """Open a Zenoh session and a :class:`ZenohLink` for ``unit``; close both on exit (yields the link).

    ``config_path``, ``port``: as :func:`fieldbus.zenoh_session.open_session`; ``key``: accept only
    gain sets signed with it; ``store_path``: persist each applied set there (:class:`~local_unit.store.Store`).
    """
    store = Store(store_path) if store_path else None
    with open_session(config_path, port) as session:
        with ZenohLink(unit, session, key=key, store=store, telemetry_period_s=telemetry_period_s) as link:
            yield link
