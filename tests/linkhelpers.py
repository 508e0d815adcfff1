"""Shared helpers for the Zenoh link's tests (test_zenoh_link*.py): the unit's key, an ack listener, raw pushes.

The ``env`` fixture they share (a unit with its link and a supervisor session) is in conftest.py.
Imported by the test modules (``from linkhelpers import ...``); pytest puts this folder on sys.path.
"""
from __future__ import annotations

import json

from contract import keys
from zenoh_helpers import wait_until

KEY = bytes(range(32))                 # the unit's HMAC key in the env fixture
OTHER_KEY = bytes(range(1, 33))


class Acks:
    """Every ack on node 1's ack key."""

    def __init__(self, session):
        self.items = []
        self.sub = session.declare_subscriber(keys.ack(1), lambda s: self.items.append(json.loads(s.payload.to_bytes())))

    def get(self, request, timeout_s=5.0):
        return wait_until(lambda: next((a for a in self.items if a["request"] == request), None), timeout_s,
                          f"ack of {request}")


def raw_push(session, payload: bytes, key=None):
    """Put ``payload`` as is on ``key`` (default: node 1's gain-set key) once the unit's subscriber matches."""
    pub = session.declare_publisher(key or keys.gainset(1))
    wait_until(lambda: pub.matching_status.matching, 5, "the unit's subscriber")
    pub.put(payload)
    pub.undeclare()


def envelope(doc, request="req-1", apply_at=None) -> bytes:
    """A push envelope for the gain-set document ``doc``, as JSON bytes."""
    return json.dumps({"request": request, "apply_at": apply_at, "gainset": doc}).encode()


def setpoint_push(y0, request="sp-1", apply_at=None, key=KEY, node=1, issued_ms=None) -> bytes:
    """A set-point push as JSON bytes, signed with ``key`` (None: unsigned), issued now unless ``issued_ms``."""
    from contract.messages import encode_push, setpoint_body, sign_push
    from supervisor.link import issue_ms
    body = setpoint_body(node, y0, issue_ms() if issued_ms is None else issued_ms)
    return encode_push(request, apply_at, body if key is None else sign_push(body, apply_at, key)).encode()
