"""Field-log replay: the unit's own integer loop run over the ADC frames of a recorded CAN log.

A python-can log (``.asc``, ``.blf``, ``.log``, ``.csv``: whatever :class:`can.LogReader`
reads) of a running loop holds what the unit received (SYNC, ADC, everything else on the bus)
and what it sent (DAC, EMCY, heartbeat). :func:`replay` feeds every received frame, in the
log's order and at the log's times, to a :class:`local_unit.node.Node` serving a fresh
:class:`local_unit.unit.Unit` (so deadlines expire as they did on the bus), and compares every
DAC frame it sends with the recorded one: sample, value, held/safe/saturated flags, version.

What the bus does not carry is given: the gain sets (the start set is the one whose version
the first recorded DAC frame carries; a later version in the DAC frames is the sample from
which the unit ran that set, so it is staged for exactly that sample) and the set-point
schedule (it travels over Zenoh). The unit starts at rest, as a freshly started unit does: a
log must begin before the unit's first sample.
"""
from __future__ import annotations

import math
import os

import can

from contract import frames as fr
from contract import gainset as gsmod
from contract.e2e import frame_crc
from contract.errors import FrameError
from local_unit.node import Node
from local_unit.unit import Staged, StageKind, Unit

from .errors import SupervisorError

HEARTBEAT_S = 1e12          # the replay never sends periodic heartbeats (they are not compared)
FIELDS = ("sample", "value", "safe", "held", "saturated", "version", "crc_ok")


class ReplayError(SupervisorError, ValueError):
    """A log or a gain set the replay cannot use (one-line message)."""


def read_log(path) -> list:
    """Every message of a python-can log file, in its order."""
    if not os.path.isfile(path):
        raise ReplayError(f"replay: expected a CAN log file, found no file {path}")
    try:
        with can.LogReader(str(path)) as reader:
            return list(reader)
    except ValueError as exc:
        raise ReplayError(f"replay: {path}: {str(exc).splitlines()[0] if str(exc) else 'unreadable'} "
                          "(expected .asc, .blf, .log, .csv, ...)") from None
    except Exception as exc:      # a damaged file: any reader may fail in its own way
        raise ReplayError(f"replay: {path}: not a readable CAN log ({type(exc).__name__}: {exc})"[:200]) from None


def load_gainsets(paths) -> list:
    """Gain sets from files (a folder stands for every ``*.json`` in it)."""
    files = []
    for p in paths:
        files += sorted(os.path.join(p, f) for f in os.listdir(p) if f.endswith(".json")) if os.path.isdir(p) else [p]
    if not files:
        raise ReplayError("replay: expected at least one --gainset FILE, found none")
    return [gsmod.load(f) for f in files]


def _decode(msg, node: int):
    """The frame of ``node``'s output in ``msg`` (Dac, Emergency, Heartbeat), or None."""
    if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
        return None
    try:
        kind, n = fr.kind_of(msg.arbitration_id)
    except FrameError:
        return None
    if n != node or kind not in ("dac", "emcy", "heartbeat"):
        return None
    try:
        return fr.decode(msg.arbitration_id, bytes(msg.data), check_crc=False)
    except FrameError:
        return kind                 # the unit's own id, but not a frame it could have sent


def _row(sample: int, dac: fr.Dac, data: bytes) -> dict:
    return {"sample": sample, "value": dac.value, "safe": dac.safe, "held": dac.held,
            "saturated": dac.saturated, "version": dac.version,
            "crc_ok": data[0] == frame_crc(fr.data_id(fr.DAC_BASE + dac.node), data)}


def recorded_dacs(messages, node: int) -> list:
    """The DAC frames ``node`` sent, as rows with absolute sample numbers (counted forward)."""
    rows, last = [], -1
    for msg in messages:
        frame = _decode(msg, node)
        if isinstance(frame, fr.Dac):
            last = fr.extend_sample(last, frame.sample)
            rows.append(_row(last, frame, bytes(msg.data)))
    return rows


def plan(rows: list, sets: list, node: int) -> tuple:
    """(start set, [(sample, GainSet)]) from the versions the recorded DAC frames carry."""
    by_v16 = {}
    for gs in sets:
        if gs.node != node:
            raise ReplayError(f"replay: gain set version {gs.version} is for node {gs.node}, the log is replayed "
                              f"for node {node}")
        if by_v16.setdefault(gs.version & 0xFFFF, gs) is not gs:
            raise ReplayError(f"replay: two gain sets share version {gs.version & 0xFFFF} (mod 2**16), "
                              "which the DAC frames cannot tell apart")
    changes, current = [], None
    for r in rows:
        if r["version"] != current:
            current = r["version"]
            if current not in by_v16:
                raise ReplayError(f"replay: the DAC frames carry version {current} from sample {r['sample']} on: "
                                  "give its gain set with --gainset")
            changes.append((r["sample"], by_v16[current]))
    return changes[0][1], changes[1:]


class _Outbox:
    """The replayed node's bus: keeps what it sends (DAC frames with their absolute sample)."""

    def __init__(self, unit: Unit):
        self.unit, self.dacs = unit, []

    def send(self, msg, timeout=None) -> None:
        kind, _ = fr.kind_of(msg.arbitration_id)
        if kind == "dac":
            data = bytes(msg.data)
            self.dacs.append(_row(self.unit.last_sample, fr.decode(msg.arbitration_id, data), data))

    def recv(self, timeout=None):
        return None


def first_difference(recorded: list, replayed: list) -> dict | None:
    """The first index where the two DAC lists differ (a missing frame counts), else None."""
    for i in range(max(len(recorded), len(replayed))):
        a = recorded[i] if i < len(recorded) else None
        b = replayed[i] if i < len(replayed) else None
        if a is None or b is None or any(a[k] != b[k] for k in FIELDS if k != "sample") or \
                (a["sample"] & 0xFFFF) != (b["sample"] & 0xFFFF):
            return {"index": i, "sample": (a or b)["sample"], "recorded": a, "replayed": b}
    return None


def replay(messages, sets, node: int | None = None, *, setpoint: float = 0.0, setpoints=(),
           adc_timeout_s: float = 0.5, fault_limit: int = 3) -> dict:
    """Replay a recorded loop; returns the report (``exact``, ``first_difference``, counts).

    Parameters
    ----------
    messages : list of can.Message
        The log (:func:`read_log`).
    sets : list of GainSet
        Every gain set the unit ran during the log.
    node : int or None
        The loop's node id (default: the gain sets' node).
    setpoint, setpoints
        The set-point at the start and [(sample, y0)] changes (as ``supervisor bench``'s ``--setpoint-at``).
    adc_timeout_s, fault_limit
        As the unit ran (``local-unit --adc-timeout``, ``--fault-limit``).
    """
    if not sets:
        raise ReplayError("replay: expected at least one gain set, found none")
    node = fr.check_node(sets[0].node if node is None else node)
    rows = recorded_dacs(messages, node)
    if not rows:
        raise ReplayError(f"replay: the log holds no DAC frame of node {node}")
    start, switches = plan(rows, sets, node)
    unit = Unit(start, node, fault_limit=fault_limit, setpoint=setpoint)
    box = _Outbox(unit)
    now = [messages[0].timestamp if messages else 0.0]
    nd = Node(box, unit, clock=lambda: now[0], adc_timeout_s=adc_timeout_s, heartbeat_s=HEARTBEAT_S)
    due = sorted([(l, Staged(StageKind.GAINSET, gs, l, f"v{gs.version}")) for l, gs in switches] +
                 [(int(l), Staged(StageKind.SETPOINT, float(y), int(l), f"y0@{l}")) for l, y in setpoints],
                 key=lambda t: t[0])
    received = 0
    for msg in messages:
        now[0] = msg.timestamp
        while due and due[0][0] <= unit.last_sample + 2:
            unit.stage(due.pop(0)[1])
        nd.poll()
        if _decode(msg, node) is None:
            nd.handle(msg)
            received += 1
    now[0] = math.inf
    nd.poll()
    diff = first_difference(rows, box.dacs)
    matched = diff["index"] if diff else len(rows)
    return {"node": node, "frames": len(messages), "received": received, "dac_recorded": len(rows),
            "dac_replayed": len(box.dacs), "matched": matched, "exact": diff is None, "first_difference": diff,
            "versions": [[rows[0]["sample"], start.version]] + [[l, gs.version] for l, gs in switches],
            "faults": unit.fault_counts()}


def replay_file(path, gainset_paths, node: int | None = None, **kw) -> dict:
    """:func:`replay` of a log file with gain-set files (or folders); the report names the log."""
    report = replay(read_log(path), load_gainsets(gainset_paths), node, **kw)
    return {"log": str(path), **report}
