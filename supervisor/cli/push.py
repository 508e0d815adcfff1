"""``supervisor push``: send a gain set to running units and wait until their loops applied it.

``--node 1,3,5-8`` pushes one file to several nodes (re-targeted to each; a signed file needs
``--key-file``), or a folder holds one file per node; every node's outcome is printed
(:mod:`supervisor.rollout`). ``--canary K`` pushes to the first K nodes, watches their
telemetry for ``--soak S`` seconds (no new faults, normal mode, the new version), then pushes
to the rest; it stops at the first failure and says where. Exit status: 0 once every unit acked
the set as applied; 1 when one rejected it (its reason on stderr), when no unit answered, when a
canary failed its soak, or when level 1's verification refuses a set (``--force`` sends it
anyway); 2 for a file or flag that cannot be used.
"""
from __future__ import annotations

import argparse
import os
import sys

from contract import gainset
from contract.errors import GainSetError
from fieldbus.keyfile import load_key
from fieldbus.zenoh_session import ZenohLinkError

from .. import link, rollout
from .common import add_zenoh_group, error, open_zenoh, subcommand_main

MAX_WAIT_S = 3600.0       # --timeout and --soak: at most an hour


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("push", help="push a gain set to units and wait for their acks",
                       description="Verify a gain set (level 1), publish it to node(s) N and wait until each "
                                   "unit's loop applied it at a sample boundary.")
    p.add_argument("gainset", metavar="GAINSET.json",
                   help="sealed gain-set document (from supervisor design), or a folder of them, one per node")
    p.add_argument("--node", default=None, metavar="N[,N-M..]",
                   help="node id(s) 1..127, e.g. 1,3,5-8 (a folder: default every node it has a file for)")
    p.add_argument("--canary", type=int, default=0, metavar="K",
                   help="push to the first K nodes, soak, then to the rest (default 0: all at once)")
    p.add_argument("--soak", type=float, default=5.0, metavar="S",
                   help="seconds the canaries must run without new faults (default 5)")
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
    if args.apply_at is not None and args.apply_at < 0:
        return error(f"--apply-at: expected a sample number >= 0, found {args.apply_at}")
    if not 0 < args.timeout <= MAX_WAIT_S:
        return error(f"--timeout: expected seconds in (0, {MAX_WAIT_S:g}], found {args.timeout}")
    try:
        nodes = None if args.node is None else rollout.parse_nodes(args.node)
    except ValueError as exc:
        return error(exc)
    if nodes is None or len(nodes) > 1 or os.path.isdir(args.gainset) or args.canary:
        return run_many(args, nodes)
    args.node = nodes[0]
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


def _checked(args, docs: dict, session) -> str | None:
    """Why the documents must not go out (level 1, another node's or another model's set), or None."""
    if args.force:
        return None
    from ..pipeline import verify_document      # numpy and scipy: only when a set is pushed
    for n, doc in docs.items():
        problems = verify_document(doc)
        if problems:
            return f"level-1 verification refused the set for node {n}: {'; '.join(problems)} (use --force to push anyway)"
        other = other_model(session, n, doc)
        if other:
            return f"the set for node {n} was designed for {other}: use --force to push it anyway"
    return None


def run_many(args, nodes) -> int:
    """Several nodes, a folder or a canary rollout: one line per node, exit 0 only if all applied."""
    if args.canary < 0 or (args.canary and nodes is not None and args.canary >= len(nodes)):
        return error(f"--canary: expected 0 <= K < the number of nodes ({len(nodes or [])}), found {args.canary}")
    if not 0 < args.soak <= MAX_WAIT_S:
        return error(f"--soak: expected seconds in (0, {MAX_WAIT_S:g}], found {args.soak}")
    try:
        key = load_key(args.key_file)           # --key-file wins over the default key file
        docs = rollout.documents(args.gainset, nodes, read_doc, key)
    except (ValueError, OSError) as exc:
        return error(exc)
    if args.canary >= len(docs):
        return error(f"--canary: expected 0 <= K < the number of nodes ({len(docs)}), found {args.canary}")

    def show(n, ack):
        if ack.get("ok"):
            print(f"node {n} applied gain set version {ack.get('version')} at sample {ack.get('sample')}", flush=True)
        else:
            print(f"node {n} did not apply the gain set: {ack.get('reason')}: {ack.get('message')}", flush=True)
    try:
        with open_zenoh(args) as session:
            refused = _checked(args, docs, session)
            if refused:
                return error(refused, 1)
            out = rollout.rollout(session, docs, args.canary, args.soak, args.apply_at, args.timeout, show)
    except (ZenohLinkError, link.LinkError) as exc:
        return error(exc, 1)
    return summary(out, len(docs))


def summary(out: dict, total: int) -> int:
    """The rollout's last line: 0 if every node applied, else one ``error:`` line saying where it stopped."""
    applied = sorted(n for n, a in out["acks"].items() if a.get("ok") and n not in out["failed"])
    if not out["failed"]:
        print(f"all {total} nodes applied the gain set")
        return 0
    for n, why in sorted(out["failed"].items()):
        if out["acks"].get(n, {}).get("ok"):
            print(f"node {n} failed the soak: {why}")
    where = {"canary": "at the canary push", "soak": "after the canary soak", "rest": "in the push to the rest"}
    rest = f"; not pushed: {', '.join(map(str, out['not_pushed']))}" if out["not_pushed"] else ""
    return error(f"{len(out['failed'])} of {total} nodes failed ({', '.join(map(str, sorted(out['failed'])))}); "
                 f"stopped {where[out['stopped']]}; applied: {', '.join(map(str, applied)) or 'none'}{rest}", 1)


def main(argv=None) -> int:
    return subcommand_main("push", argv)


if __name__ == "__main__":
    sys.exit(main())
