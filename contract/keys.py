"""Zenoh key expressions of the supervisor <-> local unit link (contract ``modal-pid/zenoh/1``).

Per node N (1..127), under the prefix ``modal-pid/v1``:

=================================  ==================  ===========================================
key expression                     direction           payload (JSON, UTF-8)
=================================  ==================  ===========================================
modal-pid/v1/node/N/gainset        supervisor -> unit  {"request": id, "apply_at": sample|null,
                                                        "gainset": <gain-set document>}
modal-pid/v1/node/N/setpoint       supervisor -> unit  {"request": id, "apply_at": sample|null, "y0": float}
modal-pid/v1/node/N/ack            unit -> supervisor  {"request": id, "kind": "gainset"|"setpoint",
                                                        "ok": bool, "version": int|null,
                                                        "reason": str|null, "message": str|null,
                                                        "sample": int|null, ["stored": bool|null],
                                                        ["y0": float]}
modal-pid/v1/node/N/telemetry      unit -> supervisor  {"node", "sample", "y0", "y", "u", "adc", "dac",
                                                        "mode", "version", "faults": {kind: count},
                                                        "time_unix_s"}
modal-pid/v1/node/N/state          queryable (unit)    {"node", "version", "gainset": <document>,
                                                        "mode", "sample", "y0", "faults", "pending",
                                                        "sample_time_unix_s", "time_unix_s"}
modal-pid/v1/alive/unit/N          liveliness token    (no payload)
=================================  ==================  ===========================================

Request ids are 1-64 characters of ``[A-Za-z0-9_.:-]`` (the supervisor sends a uuid4 hex).
``apply_at`` is the absolute sample number whose computation first uses the new value
(null: the next sample boundary); one already passed is rejected as ``late``.

Acks: ``ok: true`` is sent only once the loop applied the item at a sample boundary
(``sample`` is that sample; for a gain set, after the unit's store was written:
``stored`` true/false, null without a store). ``ok: false`` is sent at once with
``reason``, a short code, and ``message``, one line of text. Gain-set reasons are those
of ``contract.gainset.GainSetError`` (malformed, schema, checksum, signature, node,
dimensions, overflow, replay) plus ``io`` (converter scaling differs from the running
set) and ``late``; set-point reasons: malformed (not a finite number), range (outside
the ADC span), late. A payload too broken to name its request is acked with the request
id recovered from its text, or ``null``.

Telemetry: the newest sample at most every ``telemetry_period_s`` (default 0.1 s); ``y``
and ``u`` in engineering units (``y`` null in a held sample), ``faults`` only the
non-zero counters, ``time_unix_s`` the unit's clock when sent. ``mode``: 0 normal,
1 hold, 2 safe. State: ``sample_time_unix_s`` is when the unit's link last saw a new
sample (null before the first), so a reader can age a unit whose loop has stopped.
"""
from __future__ import annotations

PREFIX = "modal-pid/v1"
VERSION = "modal-pid/zenoh/1"


def gainset(node: int) -> str:
    return f"{PREFIX}/node/{node}/gainset"


def setpoint(node: int) -> str:
    return f"{PREFIX}/node/{node}/setpoint"


def ack(node: int) -> str:
    return f"{PREFIX}/node/{node}/ack"


def telemetry(node: int | str) -> str:
    return f"{PREFIX}/node/{node}/telemetry"


def state(node: int | str) -> str:
    return f"{PREFIX}/node/{node}/state"


def alive(node: int | str) -> str:
    return f"{PREFIX}/alive/unit/{node}"


ALL_TELEMETRY = telemetry("*")
ALL_STATE = state("*")
ALL_ALIVE = alive("*")


def node_of(key: str) -> int:
    """The node number in a key expression of this contract."""
    parts = str(key).split("/")
    for i, p in enumerate(parts[:-1]):
        if p in ("node", "unit") and parts[i + 1].isdigit():
            return int(parts[i + 1])
    raise ValueError(f"key expression: expected .../node/N/... or .../unit/N, found {key!r}")
