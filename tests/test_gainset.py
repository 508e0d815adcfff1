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


# -- the size and nesting bounds, checked before json.loads (issue 9, defect 4) -------------------------

def _padded(res, size):
    """A valid sealed document of about ``size`` bytes (a long design note), checksum and all."""
    doc = _doc(res)
    doc["design"]["notes"] = ["x" * 1000] * (size // 1000)
    return gainset.seal(doc)


def _deep(depth, inner="1"):
    return '{"schema": ' + "[" * depth + inner + "]" * depth + "}"


def test_a_real_n8_gain_set_fits_the_bounds_with_room_to_spare():
    from supervisor.pipeline import build
    from supervisor.spec import DesignSpec, ModelSpec
    doc = build(DesignSpec(model=ModelSpec(kind="sopdt", delay_s=6.0), version=2)).doc
    raw = gainset.dumps(doc).encode()
    assert doc["n"] == gainset.N_MAX and len(raw) * 4 < gainset.MAX_DOC_BYTES
    assert gainset.parse(raw).n == 8


@pytest.mark.parametrize("depth", [gainset.MAX_DEPTH, 1000, 30_000])
def test_a_deeply_nested_document_is_refused_as_malformed_before_it_is_parsed(depth):
    raw = _deep(depth)                             # depth + 1 levels with the object around it
    with pytest.raises(GainSetError, match=rf"nested at most {gainset.MAX_DEPTH} deep, found more") as exc:
        gainset.parse(raw.encode())
    assert exc.value.reason is Reason.MALFORMED and "\n" not in str(exc.value)


def test_nesting_at_the_limit_is_parsed_and_refused_only_for_its_content():
    raw = _deep(gainset.MAX_DEPTH - 1)             # the object itself is one level: MAX_DEPTH in all
    with pytest.raises(GainSetError, match="expected schema") as exc:
        gainset.parse(raw)
    assert exc.value.reason is Reason.SCHEMA


def test_brackets_and_escaped_quotes_inside_strings_do_not_count_as_nesting(paper_unconstrained):
    doc = _doc(paper_unconstrained)
    doc["design"]["notes"] = ['a \\" [[[[' + "[" * 100 + '{"' + "{" * 100]
    gs = gainset.parse(gainset.dumps(gainset.seal(doc)).encode())
    assert gs.doc["design"]["notes"][0].count("[") == 104


def test_a_valid_document_larger_than_the_size_bound_is_refused(paper_unconstrained):
    raw = gainset.dumps(_padded(paper_unconstrained, 10 * 1024 * 1024)).encode()
    with pytest.raises(GainSetError, match=rf"at most {gainset.MAX_DOC_BYTES} bytes, found {len(raw)}") as exc:
        gainset.parse(raw)
    assert exc.value.reason is Reason.MALFORMED


def test_a_decoded_document_is_held_to_the_same_bounds(paper_unconstrained):
    deep = inner = {}
    for _ in range(5000):
        inner["x"] = {}
        inner = inner["x"]
    with pytest.raises(GainSetError, match="nested at most") as exc:
        gainset.parse(dict(_doc(paper_unconstrained), design=deep))
    assert exc.value.reason is Reason.MALFORMED
    with pytest.raises(GainSetError, match=f"at most {gainset.MAX_DOC_BYTES} bytes"):
        gainset.parse(_padded(paper_unconstrained, 100_000))


def test_load_refuses_a_deep_or_huge_file_naming_it(tmp_path, paper_unconstrained):
    deep, huge = tmp_path / "deep.json", tmp_path / "huge.json"
    deep.write_text(_deep(20_000))
    huge.write_text(gainset.dumps(_padded(paper_unconstrained, 200_000)))
    with pytest.raises(GainSetError, match=r"deep\.json: gain set: expected JSON nested at most"):
        gainset.load(deep)
    with pytest.raises(GainSetError, match=r"huge\.json: gain set: expected at most"):
        gainset.load(huge)


def test_loads_is_the_bounded_json_loads_every_entry_point_uses():
    assert gainset.loads(b'{"a": [1, {"b": "]]]"}]}') == {"a": [1, {"b": "]]]"}]}
    with pytest.raises(GainSetError, match="invalid JSON"):
        gainset.loads(b'{"a": ')
    with pytest.raises(GainSetError, match="nested at most 3 deep"):
        gainset.loads(b"[[[[]]]]", max_depth=3)


def test_local_unit_and_supervisor_push_refuse_a_deep_file_in_one_line(tmp_path, capsys):
    from local_unit import cli as unit_cli
    from supervisor.cli import main as supervisor_main
    deep = tmp_path / "deep.json"
    deep.write_text(_deep(20_000))
    assert unit_cli.main(["--gainset", str(deep), "--no-zenoh", "--max-samples", "1"]) == 2
    assert supervisor_main(["push", str(deep), "--node", "1"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and all(l.startswith("error: ") and "nested at most" in l for l in lines), lines


def test_the_bounds_table_in_the_docstring_shows_the_constants():
    import re
    rows = dict(re.findall(r"^``([A-Z_]+)``\s+(\d+)\s", gainset.__doc__, re.M))
    assert rows == {name: str(getattr(gainset, name)) for name in ("MAX_DOC_BYTES", "MAX_DEPTH", "VERSION_AHEAD_MS")}
