"""Zenoh key expressions of the supervisor <-> local unit link (contract ``modal-pid/zenoh/1``).

Per node N (1..127), under the prefix ``modal-pid/v1``:

=================================  ==================  ==========================================
key expression                     direction           payload (:mod:`contract.messages`)
=================================  ==================  ==========================================
modal-pid/v1/node/N/gainset        supervisor -> unit  gainset push
modal-pid/v1/node/N/setpoint       supervisor -> unit  setpoint push
modal-pid/v1/node/N/mode           supervisor -> unit  mode push (manual output / automatic)
modal-pid/v1/node/N/ack            unit -> supervisor  ack (one per push)
modal-pid/v1/node/N/telemetry      unit -> supervisor  telemetry
modal-pid/v1/node/N/state          queryable (unit)    state
modal-pid/v1/alive/unit/N          liveliness token    (no payload)
=================================  ==================  ==========================================

The payloads, request ids, ``apply_at``, acks and their reason codes are described
in :mod:`contract.messages`, which both ends use to build and read them.
"""
from __future__ import annotations

PREFIX = "modal-pid/v1"
VERSION = "modal-pid/zenoh/1"


def gainset(node: int) -> str:
    return f"{PREFIX}/node/{node}/gainset"


def setpoint(node: int) -> str:
    return f"{PREFIX}/node/{node}/setpoint"


def mode(node: int) -> str:
    return f"{PREFIX}/node/{node}/mode"


def ack(node: int) -> str:
    return f"{PREFIX}/node/{node}/ack"


def telemetry(node: int | str) -> str:
    return f"{PREFIX}/node/{node}/telemetry"


def state(node: int | str) -> str:
    return f"{PREFIX}/node/{node}/state"


def alive(node: int | str) -> str:
    return f"{PREFIX}/alive/unit/{node}"


ALL_ALIVE = alive("*")


def node_of(key: str) -> int:
    """The node number in a key expression of this contract."""
    parts = str(key).split("/")
    for i, p in enumerate(parts[:-1]):
        if p in ("node", "unit") and parts[i + 1].isdigit():
            return int(parts[i + 1])
    raise ValueError(f"key expression: expected .../node/N/... or .../unit/N, found {key!r}")
