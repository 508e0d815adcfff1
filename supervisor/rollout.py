"""Gain sets to many units at once: node lists, one document per node, fan-out pushes and canary rollouts.

``supervisor push --node 1,3,5-8 FILE`` (or a folder of per-node files) is built from these:

- :func:`parse_nodes` reads a node list; :func:`documents` gives each node its document (one
  file re-targeted to every node, or the folder's file for that node);
- :func:`push_many` pushes them all at once (:func:`supervisor.link.push` per node, in parallel)
  and returns one result per node;
- :func:`rollout` pushes to ``canary`` nodes first, lets them run for ``soak_s`` seconds while
  their telemetry is watched (:func:`soak`, :func:`soak_problem`), then pushes to the rest; it
  stops at the first phase that fails and says which nodes were never pushed.
"""
from __future__ import annotations

import os
import re
import time
from concurrent.futures import ThreadPoolExecutor

from contract import gainset
from contract.frames import NODE_MAX, NODE_MIN

from . import link

MAX_PARALLEL = 32          # pushes in flight at once


def parse_nodes(text) -> list[int]:
    """``"1,3,5-8"`` -> [1, 3, 5, 6, 7, 8] (sorted, each once); ValueError naming what is wrong."""
    nodes = set()
    for part in str(text).split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise ValueError(f"--node: expected node ids and ranges like 1,3,5-8, found {text!r}")
        lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
        if lo > hi or not NODE_MIN <= lo <= hi <= NODE_MAX:
            raise ValueError(f"--node: expected ids {NODE_MIN}..{NODE_MAX} (ranges low-high), found {part.strip()!r}")
        nodes.update(range(lo, hi + 1))
    return sorted(nodes)


def retarget(doc: dict, node: int, key: bytes | None = None) -> dict:
    """``doc`` for ``node``: unchanged if it is for it; else sealed again for ``node`` (signed with ``key``).

    A signed document needs ``key`` to be sent to another node (its signature covers the node).
    """
    if doc.get("node") == node:
        return doc
    if doc.get("signature") and key is None:
        raise ValueError(f"the set is signed for node {doc.get('node')!r}: sending it to node {node} needs "
                         "--key-file to sign it again")
    return gainset.seal(dict(doc, node=node), key)


def documents(path: str, nodes, read, key: bytes | None = None) -> dict:
    """{node: document}: ``path`` a file (re-targeted to each node) or a folder of ``*.json``, one per node.

    ``read(path) -> dict`` reads one document; ``nodes`` None means every node of the folder.
    """
    if not os.path.isdir(path):
        if nodes is None:
            raise ValueError(f"--node: expected the node(s) to push {path} to, found none")
        doc = read(path)
        return {n: retarget(doc, n, key) for n in nodes}
    by_node = {}
    for name in sorted(os.listdir(path)):
        if name.endswith(".json"):
            doc = read(os.path.join(path, name))
            if doc.get("node") in by_node:
                raise ValueError(f"{path}: expected one gain set per node, found two for node {doc.get('node')!r} "
                                 f"({by_node[doc['node']][0]}, {name})")
            by_node[doc.get("node")] = (name, doc)
    missing = sorted(set(nodes or ()) - set(by_node))
    if missing or not by_node:
        raise ValueError(f"{path}: expected a gain set for node(s) {', '.join(map(str, missing or ['any']))}, "
                         f"found {'files for ' + ', '.join(map(str, sorted(by_node, key=str))) if by_node else 'none'}")
    chosen = sorted(by_node, key=str) if nodes is None else nodes
    return {n: gainset.seal(by_node[n][1], key) if key else by_node[n][1] for n in chosen}


def push_many(session, docs: dict, apply_at=None, timeout_s: float = 5.0) -> dict:
    """Push every node its document at once; {node: ack dict}, a failed link as ``ok`` False, ``reason`` "link"."""
    def one(node):
        try:
            return link.push(session, node, docs[node], apply_at=apply_at, timeout_s=timeout_s)
        except (link.LinkError, ValueError) as exc:
            return {"ok": False, "kind": "gainset", "reason": "link", "message": str(exc), "sample": None}
    with ThreadPoolExecutor(max_workers=max(1, min(MAX_PARALLEL, len(docs)))) as pool:
        return dict(zip(docs, pool.map(one, docs)))


def soak_problem(first: dict | None, last: dict | None, version: int, age_s, stale_s: float = 1.0) -> str | None:
    """What is wrong with a canary after its soak, from its first and last telemetry with the new set.

    None when it runs ``version`` in normal mode, its fault counters did not grow since ``first``
    and its last telemetry is at most ``stale_s`` old.
    """
    if last is None:
        return "no telemetry during the soak"
    if last.get("version") != version:
        return f"runs version {last.get('version')}, not {version}"
    grown = {k: v - (first or {}).get("faults", {}).get(k, 0) for k, v in (last.get("faults") or {}).items()}
    grown = {k: d for k, d in grown.items() if d > 0}
    if grown:
        return "faults during the soak: " + ", ".join(f"{k} +{d}" for k, d in sorted(grown.items()))
    if last.get("mode") not in (0, None):
        return f"in mode {last.get('mode')} (1 hold, 2 safe), not normal"
    if age_s is None or age_s > stale_s:
        return f"telemetry stopped ({age_s:.1f} s old at the end of the soak)" if age_s is not None else \
            "no telemetry during the soak"
    return None


def soak(cache, versions: dict, soak_s: float, clock=time.monotonic, sleep=time.sleep,
         stale_s: float = 1.0, before: dict | None = None) -> dict:
    """Watch ``cache`` (a :class:`supervisor.link.TelemetryCache`) for ``soak_s``: {node: problem or None}.

    ``versions`` {node: the version just applied}; ``before`` {node: telemetry from just before
    the push}, the fault counts new faults are counted from (default: the first telemetry of the
    new version). A node fails as soon as a problem shows (the soak goes on for the others), or
    at the end by :func:`soak_problem`.
    """
    first: dict = dict(before or {})
    failed: dict = {}
    end = clock() + soak_s
    while True:
        for n, version in versions.items():
            tel = cache.latest.get(n)
            if n in failed or tel is None or tel.get("version") != version:
                continue
            first.setdefault(n, tel)
            problem = soak_problem(first[n], tel, version, 0.0, stale_s)
            if problem:
                failed[n] = problem
        if clock() >= end:
            break
        sleep(min(0.02, max(0.0, end - clock())))
    for n, version in versions.items():
        if n not in failed:
            failed[n] = soak_problem(first.get(n), cache.latest.get(n), version, cache.age_s(n), stale_s)
    return failed


def _latest(cache, nodes, wait_s: float = 1.0, clock=time.monotonic) -> dict:
    """The newest telemetry of ``nodes`` (waiting up to ``wait_s`` for the ones not heard yet)."""
    deadline = clock() + wait_s
    while not all(n in cache.latest for n in nodes) and clock() < deadline:
        time.sleep(0.01)
    return {n: cache.latest[n] for n in nodes if n in cache.latest}


def rollout(session, docs: dict, canary: int = 0, soak_s: float = 5.0, apply_at=None, timeout_s: float = 5.0,
            on_result=None) -> dict:
    """Push ``docs`` {node: document}: ``canary`` nodes first, soak, then the rest; stop at the first failure.

    ``on_result(node, ack)`` is called for each push as its phase ends. Returns ``{"acks": {node:
    ack}, "failed": {node: why}, "stopped": None | "canary" | "soak" | "rest", "not_pushed": [node]}``.
    """
    nodes = list(docs)
    phases = [("canary", nodes[:canary]), ("rest", nodes[canary:])] if canary else [("rest", nodes)]
    out = {"acks": {}, "failed": {}, "stopped": None, "not_pushed": []}
    cache = link.TelemetryCache(session) if canary else None
    try:
        for i, (name, phase) in enumerate(phases):
            before = _latest(cache, phase) if name == "canary" else {}
            acks = push_many(session, {n: docs[n] for n in phase}, apply_at, timeout_s)
            for n, ack in acks.items():
                out["acks"][n] = ack
                if not ack.get("ok"):
                    out["failed"][n] = f"{ack.get('reason') or 'rejected'}: {ack.get('message') or ''}".rstrip(": ")
                if on_result is not None:
                    on_result(n, ack)
            if not out["failed"] and name == "canary":
                problems = soak(cache, {n: docs[n].get("version") for n in phase}, soak_s, before=before)
                out["failed"].update({n: p for n, p in problems.items() if p})
                name = "soak" if out["failed"] else name
            if out["failed"]:
                out["stopped"] = name
                out["not_pushed"] = [n for _, later in phases[i + 1:] for n in later]
                break
    finally:
        if cache is not None:
            cache.close()
    return out
