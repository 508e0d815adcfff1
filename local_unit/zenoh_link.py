"""The local unit's end of the supervisor link (Zenoh): pushes in, acks and telemetry out.

Zenoh callbacks never touch the loop: a valid gain set, set-point or mode is only *staged*
(``unit.stage``) and the loop applies it at a sample boundary; an invalid one is
answered at once with ``ok: false`` and its reason. One link thread ("pump") drains
``unit.acks`` (an ``ok: true`` ack goes out only after the loop applied the item, and
after the store was written), publishes telemetry from ``unit.records`` at most every
``telemetry_period_s`` and sends the queued rejections. The loop returns reason codes;
the prose of a refusal is made here (:func:`contract.messages.describe`). Keys:
``contract.keys``; payloads: ``contract.messages`` and :mod:`local_unit.payloads`.

What a push must pass before it is staged (bounds, the clock bound on versions, replay
against the floor and the staged sets, the ``apply_at`` horizon, room in the stage box) is
:mod:`local_unit.admission`; a set superseded by a newer one due sooner is refused at once.

Secure by default: with a key only sets signed with it are staged; without one every
pushed set is refused (``signature``, :data:`NO_KEY` says what to do) unless the link was
opened with ``allow_unsigned`` (``local-unit --allow-unsigned``). See ``docs/security.md``.
Control pushes (set-points and manual / auto modes) are signed with the same key and checked,
with a replay floor per kind, by :mod:`local_unit.mode_push`; a lease that runs out is
reported in one line.
"""
from __future__ import annotations

import collections
import contextlib
import json
import sys
import threading
import time

from contract import gainset, keys
from contract.errors import GainSetError
from contract.messages import Ack, MessageError, Reason, decode_push, describe
from fieldbus.zenoh_session import open_session

from . import admission, mode_push, payloads
from .faults import Fault
from .store import Store
from .unit import Staged, StageKind


NO_KEY = ("gain set: this unit has no key and refuses every pushed set; give it the supervisor's key "
          "(supervisor keygen, then --key-file or the default key file) or start it with --allow-unsigned")


class ZenohLink:
    """Serve one :class:`~local_unit.unit.Unit` on an open Zenoh session (a context manager).

    Parameters
    ----------
    unit : local_unit.unit.Unit
    session : zenoh.Session
        Opened by the caller (see :func:`fieldbus.zenoh_session.open_session`), not closed here.
    key : bytes or None
        HMAC key: when set, only gain sets, set-points and modes signed with it are accepted.
    allow_unsigned : bool
        Without a key, every push is refused (``signature``) unless this is True; then any
        well-formed one is accepted (``local-unit --allow-unsigned``). Ignored with a key.
    store : Store or None
        Where an applied gain set is persisted before its ack goes out.
    telemetry_period_s : float
        Shortest interval between telemetry messages.
    log : file or None
        Where rejections are reported (one line each; default stderr).
    wall_clock_s : callable
        The unit's UTC clock, s (the version bound; the attribute of that name can be replaced).
    sample_period_s : float or None
        The unit's sample period, which turns a manual lease into samples (default: the period
        its gain set was designed for).
    """

    def __init__(self, unit, session, key: bytes | None = None, store: Store | None = None,
                 telemetry_period_s: float = 0.1, log=None, allow_unsigned: bool = False, wall_clock_s=time.time,
                 sample_period_s: float | None = None):
        if not telemetry_period_s > 0:
            raise ValueError(f"telemetry_period_s: expected seconds > 0, found {telemetry_period_s!r}")
        self.unit, self.session, self.key, self.store = unit, session, key, store
        self.allow_unsigned = bool(allow_unsigned) and key is None
        self.node = unit.node
        self.period = float(telemetry_period_s)
        self.log = log or sys.stderr
        self.wall_clock_s = wall_clock_s
        self.sample_period_s = sample_period_s
        self.floors = {"setpoint": 0, "mode": 0}   # issued_ms of the newest control push accepted, per kind
        self._lapses = unit.faults.get(Fault.LEASE, 0)   # manual leases that ran out (a gateway knows none)
        self.floor = max(unit.gs.version, store.floor() if store is not None else 0)   # highest version applied
        self.room = min(unit.inbox.capacity, unit.acks.capacity)
        self.pending: dict[str, tuple] = {}        # request -> (kind, GainSet or y0, apply_at)
        self.counts = collections.Counter()        # accepted / rejected / acked / telemetry
        self._lock = threading.Lock()
        self._out: collections.deque[Ack] = collections.deque()     # acks waiting for the pump
        self._wake, self._stop = threading.Event(), threading.Event()
        self._last_pub, self._last_sample, self._seen_sample, self._sample_time = 0.0, None, None, None
        self._dropped = 0                          # acks the unit's full queue dropped, as last reported
        self._decls = []
        self._closed = False
        try:
            self._ack_pub = self._declare(session.declare_publisher(keys.ack(self.node)))
            self._tel_pub = self._declare(session.declare_publisher(keys.telemetry(self.node)))
            self._declare(session.declare_subscriber(keys.gainset(self.node), self._on_gainset))
            self._declare(session.declare_subscriber(keys.setpoint(self.node), self._on_setpoint))
            self._declare(session.declare_subscriber(keys.mode(self.node), self._on_mode))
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
        request = None
        try:
            request, env = decode_push(bytes(sample.payload.to_bytes()), "gainset")
            at = env.get("apply_at")
            with self._lock:
                self._check_new(request, "gainset")
                try:
                    if self.key is None and not self.allow_unsigned:
                        raise GainSetError(NO_KEY, reason=Reason.SIGNATURE)
                    gs = gainset.parse(env.get("gainset"), node=self.node, key=self.key)
                except GainSetError as exc:
                    raise MessageError(str(exc), exc.reason) from None
                staged, due = self._staged(), admission.due(at, self.unit.last_sample)
                admission.check_version(gs.version, due, now_ms=int(self.wall_clock_s() * 1000),
                                        active=self.unit.gs.version, floor=self.floor, staged=staged.values())
                if gs.io != self.unit.gs.io:
                    raise MessageError(describe(Reason.IO, self.unit.gs.describe_io(), gs.describe_io()), Reason.IO)
                admission.check_staging(at, self.unit.last_sample, len(self.pending), self.room, "gainset")
                superseded = {req: staged[req] for req in admission.superseded(gs.version, due, staged)}
                self.pending[request] = ("gainset", gs, at)
            self.counts["accepted"] += 1
            self.unit.stage(Staged(StageKind.GAINSET, gs, at, request))
            self._drop(superseded, (gs.version, due))
            self._wake.set()                      # the pump polls fast while anything is pending
        except MessageError as exc:
            self._reject(request or exc.request, "gainset", exc.reason, str(exc))
        except Exception as exc:                  # never leave a push un-acked (nor a traceback in Zenoh's thread)
            self._unhandled(request, "gainset", exc)

    def _on_setpoint(self, sample) -> None:
        self._on_control(sample, "setpoint")

    def _on_mode(self, sample) -> None:
        self._on_control(sample, "mode")

    def _on_control(self, sample, kind: str) -> None:
        """A set-point or mode push: the checks of :mod:`local_unit.mode_push`, then stage or reject."""
        request = None
        try:
            request, env = decode_push(bytes(sample.payload.to_bytes()), kind)
            with self._lock:
                self._check_new(request, kind)
                mode_push.check(env, kind, node=self.node, key=self.key, allow_unsigned=self.allow_unsigned,
                                floor_ms=self.floors[kind], now_ms=int(self.wall_clock_s() * 1000))
                refused = self._refusal(kind, env)
                if refused:
                    raise MessageError(refused, Reason.REJECTED, request)
                item = mode_push.item(env, kind, request, self.unit.gs, self.sample_period_s)
                admission.check_staging(item.apply_at, self.unit.last_sample, len(self.pending), self.room, kind)
                self.pending[request] = (kind, item.value, item.apply_at)
                self.floors[kind] = env.get("issued_ms", self.floors[kind])
            self.unit.stage(item)
            self._wake.set()
        except MessageError as exc:
            self._reject(request or exc.request, kind, exc.reason, str(exc))
        except Exception as exc:
            self._unhandled(request, kind, exc)

    def _refusal(self, kind: str, env: dict) -> str | None:
        """Why this unit refuses a control push that passed every check (``rejected``), or None: this one takes
        them all; a link in front of a unit without some kind (the firmware gateway: no mode) says so here."""
        return None

    def _unhandled(self, request, kind: str, exc: Exception) -> None:
        """A bug's exception in a callback: refused (``rejected``) unless the item was staged already."""
        line = f"{kind}: not handled ({type(exc).__name__}: {exc})"[:200]
        if request is not None and request in self.pending:     # staged: the loop will ack it
            print(f"local-unit: node {self.node}: {line}", file=self.log, flush=True)
        else:
            self._reject(request, kind, Reason.REJECTED, line)

    def _check_new(self, request: str, kind: str) -> None:
        if request in self.pending:
            raise MessageError(f"{kind}: request {request} is already pending")

    def _staged(self) -> dict:
        """``{request: (version, due)}`` of the gain sets pending (call with the lock held)."""
        last = self.unit.last_sample
        return {req: (gs.version, admission.due(at, last)) for req, (kind, gs, at) in self.pending.items()
                if kind == "gainset"}

    def _drop(self, superseded: dict, new: tuple) -> None:
        """Take superseded sets out of the stage box and refuse them now (one the loop took already stays)."""
        for req, old in superseded.items():
            if self.unit.inbox.remove(req) is None:
                continue
            with self._lock:
                self.pending.pop(req, None)
            self._reject(req, "gainset", Reason.REPLAY, admission.superseded_line(old, new))

    def _reject(self, request, kind: str, reason: Reason, message: str, sample: int | None = None) -> None:
        """Count, log in one line and queue the ``ok: false`` ack of a refusal (``sample``: the loop's)."""
        if kind == "gainset" and sample is None:
            self.unit.count_rejected()             # the loop counts its own refusals
        self.counts["rejected"] += 1
        at = "" if sample is None else f" at sample {sample}"
        print(f"local-unit: node {self.node}: rejected {kind} (request {request}){at}: {reason.wire}: {message}",
              file=self.log, flush=True)
        self._out.append(Ack(request, kind, False, reason=reason, message=message, sample=sample))
        self._wake.set()

    def _on_query(self, query) -> None:
        try:
            query.reply(keys.state(self.node), json.dumps(self.state(), allow_nan=False))
        except Exception as exc:     # a closing session: nothing to answer to
            print(f"local-unit: node {self.node}: state query not answered ({exc})", file=self.log)

    def state(self) -> dict:
        """The state-queryable answer (:func:`local_unit.payloads.state`)."""
        return payloads.state(self.unit, len(self.pending), self._sample_time, time.time())

    # -- the pump thread ------------------------------------------------------------------
    def _pump(self) -> None:
        while not self._stop.is_set():
            try:
                self._drain_acks()
                while self._out:
                    self._ack_pub.put(self._out.popleft().to_json())
                    self.counts["acked"] += 1
                self._publish_telemetry()
                self._report_lapses()
            except Exception as exc:           # never die: report and go on
                if self._stop.is_set():
                    break
                print(f"local-unit: node {self.node}: link error ({exc})", file=self.log, flush=True)
            self._wake.wait(0.001 if self.pending else min(0.02, self.period))
            self._wake.clear()

    def _drain_acks(self) -> None:
        """Turn the loop's ack records into acks: ok only now, after it applied the item (and the store)."""
        dropped = self.unit.acks.dropped
        if dropped != self._dropped:           # their requests stay pending; their senders time out
            print(f"local-unit: node {self.node}: the unit's ack queue dropped {dropped - self._dropped} acks",
                  file=self.log, flush=True)
            self._dropped = dropped
        while (rec := self.unit.acks.pop()) is not None:
            token, ok, reason, value, l = rec
            with self._lock:
                entry = self.pending.pop(token, None)
            if entry is None:
                continue
            kind, item, _ = entry
            if not ok:
                self._reject(token, kind, reason, self._loop_prose(reason, item, value), sample=l)
            elif kind == "setpoint":
                self._out.append(Ack(token, kind, True, self.unit.gs.version, sample=l, y0=item))
            elif kind == "mode":
                self._out.append(Ack(token, kind, True, self.unit.gs.version, sample=l,
                                     control="auto" if item is None else "manual", u=payloads.dac(self.unit.gs).to_value(value)))
            else:
                self.floor = max(self.floor, value)
                self._out.append(Ack(token, kind, True, value, sample=l, stored=self._save(item)))

    def _report_lapses(self) -> None:
        """One line per manual lease that ran out (the unit holds its output, ``control`` hold)."""
        lapses = self.unit.faults.get(Fault.LEASE, 0)
        if lapses != self._lapses:
            print(f"local-unit: node {self.node}: manual lease ran out; holding the output until auto or manual "
                  f"({lapses} lapses)", file=self.log, flush=True)
            self._lapses = lapses

    def _loop_prose(self, reason: Reason, item, value) -> str:
        """The line for a refusal the loop returned as a code and its offending value."""
        if reason is Reason.IO:
            return describe(reason, self.unit.gs.describe_io(), item.describe_io())
        expected = {Reason.NODE: self.node, Reason.REPLAY: self.unit.gs.version}.get(reason)
        return describe(reason, expected, value)

    def _save(self, gs) -> bool | None:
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
            self._tel_pub.put(json.dumps(payloads.telemetry(self.node, rec, self.unit.gs, time.time()),
                                         allow_nan=False))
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
              telemetry_period_s: float = 0.1, allow_unsigned: bool = False):
    """Open a Zenoh session and a :class:`ZenohLink` for ``unit``; close both on exit (yields the link).

    ``config_path``, ``port``: as :func:`fieldbus.zenoh_session.open_session`; ``key``: accept only
    gain sets signed with it; ``allow_unsigned``: without a key, accept unsigned sets (else none);
    ``store_path``: persist each applied set there (:class:`~local_unit.store.Store`).
    """
    store = Store(store_path) if store_path else None
    with open_session(config_path, port) as session:
        with ZenohLink(unit, session, key=key, store=store, telemetry_period_s=telemetry_period_s,
                       allow_unsigned=allow_unsigned) as link:
            yield link
