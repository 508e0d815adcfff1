import json

import pytest

from contract.reasons import Reason

from contract import gainset
from contract.errors import GainSetError


def _doc(res):
    return json.loads(json.dumps(res.doc))


def test_a_sealed_document_parses_to_integers(paper_unconstrained):
    gs = gainset.parse(gainset.dumps(paper_unconstrained.doc))
    assert gs.n == 3 and len(gs.A) == 9 and len(gs.K) == 4
    assert all(isinstance(v, int) for v in gs.A + gs.B + gs.C + gs.F + gs.K)


@pytest.mark.parametrize("mutate, reason, match", [
    (lambda d: d.update(schema="modal-pid/gainset/9"), "schema", "expected schema"),
    (lambda d: d["K"]["q"].append(1), "dimensions", "must have 4 entries"),
    (lambda d: d["A"]["q"].pop(), "dimensions", "must be 3 rows"),
    (lambda d: d["K"]["q"].__setitem__(0, 1 << 40), "overflow", "does not fit int32"),
    (lambda d: d["K"].__setitem__("shift", 45), "overflow", "must be in"),
    (lambda d: d["q_format"].__setitem__("x", 24), "overflow", "no int32 headroom"),
    (lambda d: d["K"]["q"].__setitem__(0, "7"), "malformed", "must hold integers"),
    (lambda d: d.update(node=300), "overflow", "'node' must be in"),
])
def test_each_bad_field_is_rejected_with_its_reason(paper_unconstrained, mutate, reason, match):
    doc = _doc(paper_unconstrained)
    mutate(doc)
    with pytest.raises(GainSetError, match=match) as exc:
        gainset.parse(gainset.seal(doc))
    assert exc.value.reason is Reason.from_wire(reason)


def test_a_changed_value_without_a_new_checksum_fails_the_checksum(paper_unconstrained):
    doc = _doc(paper_unconstrained)
    doc["K"]["q"][0] += 1
    with pytest.raises(GainSetError, match="checksum mismatch") as exc:
        gainset.parse(doc)
    assert exc.value.reason is Reason.CHECKSUM


def test_truncated_payload_is_malformed(paper_unconstrained):
    raw = gainset.dumps(paper_unconstrained.doc).encode()
    with pytest.raises(GainSetError, match="invalid JSON") as exc:
        gainset.parse(raw[: len(raw) // 2])
    assert exc.value.reason is Reason.MALFORMED


def test_signature_is_checked_only_with_a_key_and_covers_the_version(paper_unconstrained):
    key = b"k" * 32
    signed = gainset.seal(_doc(paper_unconstrained), key)
    assert gainset.parse(signed, key=key).version == 1
    with pytest.raises(GainSetError, match="signature does not match"):
        gainset.parse(signed, key=b"x" * 32)
    unsigned = gainset.seal(_doc(paper_unconstrained))
    with pytest.raises(GainSetError, match="found none"):
        gainset.parse(unsigned, key=key)
    bumped = dict(signed, version=99)
    bumped["checksum"] = gainset.compute_checksum(bumped)     # attacker re-checksums but cannot re-sign
    with pytest.raises(GainSetError, match="signature"):
        gainset.parse(bumped, key=key)


def test_replay_and_other_node_are_rejected(paper_unconstrained):
    doc = paper_unconstrained.doc
    with pytest.raises(GainSetError, match="not newer") as exc:
        gainset.parse(doc, active_version=1)
    assert exc.value.reason is Reason.REPLAY
    with pytest.raises(GainSetError, match="this unit is node 2"):
        gainset.parse(doc, node=2)


def test_load_names_the_file(tmp_path):
    p = tmp_path / "g.json"
    p.write_text("{nope")
    with pytest.raises(GainSetError, match=r"g\.json: gain set: expected a JSON object"):
        gainset.load(p)
    with pytest.raises(GainSetError, match="cannot be read"):
        gainset.load(tmp_path / "missing.json")


def test_gainset_error_takes_its_reason_in_the_constructor_and_load_keeps_it(tmp_path):
    err = GainSetError("gain set: expected schema 'modal-pid/gainset/1', found None", reason=Reason.SCHEMA)
    assert err.reason is Reason.SCHEMA and isinstance(err, ValueError)
    p = tmp_path / "g.json"
    p.write_text("{nope")
    with pytest.raises(GainSetError) as exc:
        gainset.load(p)
    assert exc.value.reason is Reason.MALFORMED
    with pytest.raises(GainSetError) as exc:
        gainset.load(tmp_path / "missing.json")
    assert exc.value.reason is Reason.MISSING
