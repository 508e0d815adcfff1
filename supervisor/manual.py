"""The supervisor's end of manual mode (issue 11): signed mode pushes and their acks.

A mode push travels like a set-point (:class:`supervisor.link.Pending` on
:func:`contract.keys.mode`, the same ack waiting), with a body that
:func:`contract.messages.mode_body` builds and :func:`contract.messages.sign_mode` signs with
the gain sets' HMAC key. ``issued_ms`` is the UTC clock in ms, made strictly increasing within
this process (:func:`issue_ms`), since the unit refuses a push not newer than the last it took.
Used by ``supervisor manual``, ``supervisor auto`` and the tuning experiment.
"""
from __future__ import annotations

import threading
import time

from contract import keys
from contract.messages import mode_body, sign_mode

from . import link

DEFAULT_LEASE_S = 30.0
_issued = [0]
_issued_lock = threading.Lock()


def issue_ms(wall_clock_s=time.time) -> int:
    """The UTC clock in ms, above every value this process issued before."""
    with _issued_lock:
        _issued[0] = max(int(wall_clock_s() * 1000), _issued[0] + 1)
        return _issued[0]


def set_mode(session, node: int, mode: str, u: float | None = None, lease_s: float = DEFAULT_LEASE_S,
             key: bytes | None = None, apply_at=None, timeout_s: float = 5.0) -> dict:
    """Send ``manual`` (output ``u``, engineering units, for ``lease_s``) or ``auto``; return the ack.

    The ack is a dict as :func:`supervisor.link.push` returns (``ok`` True once the loop applied
    it, with ``control`` and ``u``, the output in force); unsigned when ``key`` is None.

    Raises
    ------
    contract.messages.MessageError
        A body the unit would refuse as malformed (bad ``u`` or ``lease_s``).
    supervisor.link.LinkError
        Nothing subscribes to the node's mode key, or no ack within ``timeout_s``.
    """
    body = mode_body(node, mode, issue_ms(), u=u, lease_s=lease_s)
    if key is not None:
        body = sign_mode(body, apply_at, key)
    deadline = time.monotonic() + timeout_s
    p = link.Pending(session, node, "mode", keys.mode(node), body, apply_at, timeout_s)
    return link._finish(p, deadline, session)
