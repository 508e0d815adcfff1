"""``supervisor push``: send a gain set to a running unit and wait until its loop applied it.

Exit status: 0 once the unit acked the set as applied; 1 when it rejected it (its reason
on stderr), when no unit answered, or when level 1's verification refuses the set
(``--force`` sends it anyway); 2 for a file or flag that cannot be used.
"""
from __future__ import annotations

import argparse
import sys

from contract import gainset
from contract.errors import GainSetError
from fieldbus.keyfile import load_key
from fieldbus.zenoh_session import ZenohLinkError

from .. import link
from .common import add_zenoh_group, error, open_zenoh, subcommand_main


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("push", help="push a gain set to a unit and wait for its ack",
                       description="Verify a gain set (level 1), publish it to node N and wait until the unit's "
                                   "loop applied it at a sample boundary.")
    p.add_argument("gainset", metavar="GAINSET.json", help="sealed gain-set document (from supervisor design)")
    p.add_argument("--node", type=int, required=True, help="node id 1..127")
    p.add_argument("--apply-at", type=int, default=None, metavar="SAMPLE",
                   help="switch exactly at this sample (default: the next sample boundary)")
    p.add_argument("--key-file", metavar="FILE", default=None,
                   help="re-seal and sign the set with the HMAC key in FILE (hex or raw bytes; "
                        "default: the default key file when it exists)")
    p.add_argument("--force", action="store_true", help="push even if level 1's verification refuses the set")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S", help="seconds to wait for the ack (default 5)")
    add_zenoh_group(p)
    p.set_defaults(func=run)
    return p


def _model(doc: dict):
    """(name, [A, B, C, dt] as flat float arrays) of a gain set's design record, or None parts."""
    import numpy as np
    m = (doc.get("design") or {}).get("model") or {}
    try:
        parts = [np.asarray(m[k], dtype=float).ravel() for k in ("A", "B", "C", "dt")]
    except (KeyError, TypeError, ValueError):
        parts = None
    n = len(parts[1]) if parts else "?"
    return m.get("name") or f"unnamed, n={n}", parts


def other_model(session, node: int, doc: dict) -> str | None:
    """A sentence when the unit runs a set designed for another plant model, else None."""
    import numpy as np
    state = link.query_state(session, node, timeout_s=1.0).get(node)
    if not state or not isinstance(state.get("gainset"), dict):
        return None             # no unit: the push itself says so
    (new_name, new), (old_name, old) = _model(doc), _model(state["gainset"])
    if new is None or old is None:
        return None
    if all(a.shape == b.shape and np.allclose(a, b, rtol=1e-9, atol=1e-12) for a, b in zip(new, old)):
        return None
    return f"model {new_name!r}, but node {node} runs a set designed for model {old_name!r}"


def read_doc(path: str) -> dict:
    """The JSON object in ``path``, within the gain-set bounds (size, nesting) before it is parsed.

    Raises
    ------
    ValueError
        One line naming the file: unreadable, beyond a bound, not JSON, or not an object
        (:class:`~contract.errors.GainSetError` for the first two).
    """
    raw = gainset.read_file(path)                 # a GainSetError (a ValueError) names the file
    try:
        doc = gainset.loads(raw)
    except GainSetError as exc:
        raise ValueError(f"{path}: {exc}") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a JSON object, found {type(doc).__name__}")
    return doc


def run(args) -> int:
    if not 1 <= args.node <= 127:
        return error(f"--node: expected 1..127, found {args.node}")
    if args.apply_at is not None and args.apply_at < 0:
        return error(f"--apply-at: expected a sample number >= 0, found {args.apply_at}")
    if not args.timeout > 0:
        return error(f"--timeout: expected seconds > 0, found {args.timeout}")
    try:
        doc = read_doc(args.gainset)
        key = load_key(args.key_file)           # --key-file wins over the default key file
        if key is not None:
            doc = gainset.seal(doc, key)
    except (ValueError, OSError) as exc:
        return error(exc)
    if doc.get("node") != args.node and not args.force:
        return error(f"{args.gainset} is for node {doc.get('node')!r}, not node {args.node} "
                     "(use --force to send it anyway)", 1)
    from ..pipeline import verify_document      # numpy and scipy: only when a set is pushed
    problems = verify_document(doc)
    if problems and not args.force:
        return error(f"level-1 verification refused {args.gainset}: {'; '.join(problems)} "
                     "(use --force to push anyway)", 1)
    try:
        with open_zenoh(args) as session:
            other = None if args.force else other_model(session, args.node, doc)
            if other:
                return error(f"{args.gainset} was designed for {other}: use --force to push it anyway", 1)
            ack = link.push(session, args.node, doc, apply_at=args.apply_at, timeout_s=args.timeout)
    except (ZenohLinkError, link.LinkError, GainSetError) as exc:
        return error(exc, 1)
    return report(args.node, "gain set", ack, args.apply_at)


def report(node: int, what: str, ack: dict, apply_at=None) -> int:
    """Print the outcome of an ack; 0 when applied, 1 when rejected."""
    if not ack.get("ok"):
        msg = str(ack.get("message") or "").removeprefix("gain set: ").removeprefix(f"{ack.get('kind')}: ")
        reason = ack.get("reason") or "rejected"
        return error(f"node {node} rejected {what}: {reason}" + (f" ({msg})" if msg else ""), 1)
    where = f" at sample {ack['sample']}" if ack.get("sample") is not None else ""
    value = f"version {ack.get('version')}" if ack.get("kind") == "gainset" else f"y0 = {ack.get('y0')}"
    print(f"node {node} applied {what} {value}{where}")
    if apply_at is not None and ack.get("sample") is not None and ack["sample"] != apply_at:
        print(f"warning: node {node} applied it at sample {ack['sample']}, not at --apply-at {apply_at}",
              file=sys.stderr)
    if ack.get("stored") is False:
        print(f"warning: node {node} could not write its store; a restart would lose this set", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return subcommand_main("push", argv)


if __name__ == "__main__":
    sys.exit(main())
