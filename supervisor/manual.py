"""The supervisor's end of manual mode (issue 11): signed mode pushes and their acks.

A mode push is a control push like a set-point (:func:`supervisor.link.send_control` on
:func:`contract.keys.mode`, the same ack waiting), with a body that
:func:`contract.messages.mode_body` builds and :func:`contract.messages.sign_push` signs with
the gain sets' HMAC key. ``issued_ms`` is the UTC clock in ms, made strictly increasing within
this process (:func:`supervisor.link.issue_ms`), since the unit refuses a push not newer than
the last it took. Used by ``supervisor manual``, ``supervisor auto`` and the tuning experiment.
"""
from __future__ import annotations

import time

from contract.messages import mode_body

from . import link
from .link import issue_ms

__all__ = ["DEFAULT_LEASE_S", "issue_ms", "set_mode"]

DEFAULT_LEASE_S = 30.0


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
    deadline = time.monotonic() + timeout_s
    body = mode_body(node, mode, issue_ms(), u=u, lease_s=lease_s)
    return link.finish(link.send_control(session, node, "mode", body, key, apply_at, timeout_s), deadline, session)
