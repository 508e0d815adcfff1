"""Row 7, bad gain sets over Zenoh: every kind of refusal, then a flood of 1,000 pushes a second.

A loop runs in real time with the unit's Zenoh link (an HMAC key, a store; :class:`faults.live.LiveLoop`).
A second session pushes, one at a time, a payload of each bad kind: broken envelopes, another
schema, a wrong checksum, unsigned, signed with another key, another node, wrong dimensions,
int32 and accumulator overflows, a Q-format without headroom, a replayed version, other
converters, an ``apply_at`` already passed, version 2**63-1 unsigned, JSON nested 10,000 deep, a
valid signed set of 10 MB. Then it floods bad sets at 1,000 per second. Every push must be
answered by one ``ok: false`` ack with its reason and counted (``rejected_gainset``); none may
be applied; the store must not change; the loop must keep its rate (every sample the plant
missed must be explained by the host, as in row 10).
"""
from __future__ import annotations

import copy
import json
import tempfile
import threading
import time

from contract import keys
from fieldbus.zenoh_session import open_session

from .harness import free_port
from .live import LiveLoop, signed
from .record import Result, Tally

ANY = "any refusal"


def kinds(doc: dict, last_sample: int) -> list:
    """(name, envelope text with REQ for the request id, the reason(s) expected)."""
    def env(gs, at=None):
        return json.dumps({"request": "REQ", "apply_at": at, "gainset": gs})

    good = signed(doc, version=2)
    tampered = copy.deepcopy(good)
    tampered["K"]["q"][0] += 1
    wide = copy.deepcopy(doc["io"])
    wide["adc"] = dict(wide["adc"], bits=10, zero=341)
    big_design = dict(doc.get("design") or {}, notes="x" * (10 << 20))
    n = doc["n"]
    return [
        ("invalid JSON", '{"request": "REQ", "apply_at": null, "gainset": {"schema": ', "malformed"),
        ("an array, not an envelope", '[{"request": "REQ"}]', "malformed"),
        ("apply_at negative", env(good, -5), "malformed"),
        ("gain set not an object", env(5), "malformed"),
        ("another schema", env(signed(doc, version=2, schema="modal-pid/gainset/0")), "schema"),
        ("checksum does not match", env(tampered), "checksum"),
        ("unsigned", env(signed(doc, None, version=2)), "signature"),
        ("signed with another key", env(signed(doc, b"k" * 32, version=2)), "signature"),
        ("another node", env(signed(doc, version=2, node=2)), "node"),
        ("wrong dimensions", env(signed(doc, version=2, n=n + 1)), "dimensions"),
        ("int32 overflow", env(signed(doc, version=2, K=dict(doc["K"], q=[2 ** 31] + doc["K"]["q"][1:]))), "overflow"),
        ("int64 accumulator overflow", env(signed(doc, version=2, A=dict(doc["A"], q=[[2 ** 31 - 1] * n] * n))),
         "overflow"),
        ("Q-format without headroom", env(signed(doc, version=2, q_format=dict(doc["q_format"], x=24))), "overflow"),
        ("replayed version", env(signed(doc, version=1)), "replay"),
        ("other converters", env(signed(doc, version=2, io=wide)), "io"),
        ("apply_at passed", env(good, max(0, last_sample - 2)), "late"),
        ("version 2**63-1 unsigned", env(signed(doc, None, version=2 ** 63 - 1)), "signature"),
        ("JSON nested 10,000 deep", '{"request": "REQ", "apply_at": null, "gainset": ' + "[" * 10000 + "]" * 10000
         + "}", ANY),
        ("a valid signed set of 10 MB", env(signed(doc, version=2, design=big_design)), ANY),
    ]


FLOOD = ("unsigned", "checksum does not match", "replayed version", "another node")


class Pusher:
    """A second Zenoh session: puts payloads on the node's gain-set key, collects the acks by request."""

    def __init__(self, port: int, node: int):
        self.session = open_session(port=port)
        self.acks: dict = {}
        self.lock = threading.Lock()
        self.sub = self.session.declare_subscriber(keys.ack(node), self._on_ack)
        self.pub = self.session.declare_publisher(keys.gainset(node))
        deadline = time.monotonic() + 10
        while not self.pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)

    def _on_ack(self, sample) -> None:
        try:
            ack = json.loads(bytes(sample.payload.to_bytes()))
        except ValueError:
            return
        with self.lock:
            self.acks.setdefault(ack.get("request"), []).append(ack)

    def put(self, text: str, request: str) -> None:
        self.pub.put(text.replace('"REQ"', json.dumps(request), 1))

    def wait(self, requests, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if all(r in self.acks for r in requests):
                    return
            time.sleep(0.01)

    def close(self) -> None:
        for e in (self.pub, self.sub):
            e.undeclare()
        self.session.close()


def _judge(tally: Tally, name: str, acks, want) -> None:
    if not acks:
        tally.fail(f"{name}: no ack")
    elif len(acks) > 1:
        tally.fail(f"{name}: {len(acks)} acks")
    elif acks[0].get("ok"):
        tally.fail(f"{name}: acked ok (applied)")
    elif not acks[0].get("reason") or (want != ANY and acks[0]["reason"] != want):
        tally.fail(f"{name}: refused as {acks[0].get('reason')}, expected {want}")


def _flood(loop: LiveLoop, pusher: Pusher, texts: dict, seconds: float, rate: float, tally: Tally) -> tuple:
    requests, t0, s0 = [], time.monotonic(), loop.unit.last_sample
    while (elapsed := time.monotonic() - t0) < seconds:
        while len(requests) < int(elapsed * rate):
            name = FLOOD[len(requests) % len(FLOOD)]
            req = f"flood-{len(requests)}"
            pusher.put(texts[name][0], req)
            requests.append((req, name))
        time.sleep(0.0005)
    elapsed = time.monotonic() - t0
    samples = loop.unit.last_sample - s0
    pusher.wait([r for r, _ in requests], 60.0)
    for req, name in requests:
        _judge(tally, f"flood ({name})", pusher.acks.get(req), texts[name][1])
    return len(requests), elapsed, samples


def run(quick: bool = False) -> Result:
    t0 = time.perf_counter()
    tally, port = Tally(), free_port()
    with tempfile.TemporaryDirectory(prefix="faults-badsets-") as tmp, LiveLoop(tmp, port) as loop:
        before, rejected0 = loop.store_bytes(), loop.unit.faults["rejected_gainset"]
        pusher = Pusher(port, loop.unit.node)
        try:
            texts = {name: (text, want) for name, text, want in kinds(loop.doc, loop.unit.last_sample)}
            for i, (name, (text, want)) in enumerate(texts.items()):
                pusher.put(text, f"kind-{i}")
                pusher.wait([f"kind-{i}"], 10.0)
                _judge(tally, name, pusher.acks.get(f"kind-{i}"), want)
            loop.wait_samples(2)
            flood_from = loop.unit.last_sample
            flooded, secs, samples = _flood(loop, pusher, texts, 1.0 if quick else 5.0, 1000.0, tally)
        finally:
            pusher.close()
        loop.wait_samples(3)
        counted = loop.unit.faults["rejected_gainset"] - rejected0
        pushes = len(texts) + flooded
        if loop.unit.gs.version != 1:
            tally.fail(f"the unit runs version {loop.unit.gs.version} (a bad set was applied)")
        if loop.store_bytes() != before:
            tally.fail("the store changed")
        if counted != pushes:
            tally.fail(f"{pushes} bad pushes, {counted} counted as rejected_gainset")
        _, unexplained = loop.canary.explain(loop.plant.missed, loop.monitor.late_syncs, loop.period)
        for phase, missed in (("one kind at a time", [l for l in unexplained if l < flood_from]),
                              ("in the flood", [l for l in unexplained if l >= flood_from])):
            if missed:
                tally.fail(f"the loop missed {len(missed)} samples the host does not explain, {phase}")
    notes = [f"{len(texts)} kinds one at a time, then {flooded} pushes in {secs:.1f} s "
             f"({flooded / secs:.0f}/s); the loop closed {samples} samples meanwhile "
             f"({samples * loop.period / secs * 100:.0f} % of its rate)"] + tally.lines()
    return Result(7, "bad gain sets over Zenoh, and a flood", pushes, tally.failures,
                  "nothing" if not tally.failures else f"{tally.failures} pushes handled wrongly",
                  notes=notes, seconds=time.perf_counter() - t0)
