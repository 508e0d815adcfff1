"""``supervisor keygen`` and the default key end to end: design and push sign with it, a unit checks with it."""
import io
import json
import os
import stat

from contract import gainset
from fieldbus.keyfile import load_default, read_key_file
from fieldbus.zenoh_session import open_session
from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink
from supervisor.cli import main
from zenoh_helpers import Driver, free_port, make_doc, make_gs


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err


def test_keygen_writes_the_default_key_0600_and_says_where(_key_file_off_the_real_home, capsys):
    path = _key_file_off_the_real_home
    assert main(["keygen"]) == 0
    assert f"wrote a new key to {path} (mode 0600)" in capsys.readouterr().out
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600 and stat.S_IMODE(os.stat(path.parent).st_mode) == 0o700
    assert len(read_key_file(path)) == 32


def test_keygen_refuses_to_replace_a_key_without_force(_key_file_off_the_real_home, capsys):
    path = _key_file_off_the_real_home
    assert main(["keygen"]) == 0
    old = path.read_text()
    capsys.readouterr()
    assert main(["keygen"]) == 1
    assert "expected no file there, found one (--force replaces it)" in _one_error_line(capsys)
    assert path.read_text() == old
    assert main(["keygen", "--force"]) == 0 and path.read_text() != old


def test_keygen_output_writes_elsewhere_and_leaves_the_default_alone(tmp_path, capsys):
    out = tmp_path / "unit-7.key"
    assert main(["keygen", "--output", str(out)]) == 0
    assert len(read_key_file(out)) == 32 and load_default() is None


def test_keygen_output_that_cannot_be_used_is_a_one_line_error(tmp_path, capsys):
    assert main(["keygen", "--output", str(tmp_path)]) == 2
    assert "expected a file path, found a directory" in _one_error_line(capsys)
    assert main(["keygen", "--output", ""]) == 2
    assert "--output: expected a file path, found ''" in _one_error_line(capsys)


def test_design_signs_with_the_default_key_when_there_is_one(tmp_path, capsys):
    unsigned, signed = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["design", "--version", "5", "-o", str(unsigned)]) == 0
    assert "signature" not in json.loads(unsigned.read_text())
    assert main(["keygen"]) == 0
    assert main(["design", "--version", "5", "-o", str(signed)]) == 0
    doc = json.loads(signed.read_text())
    assert gainset.parse(doc, key=load_default()).version == 5
    assert doc["signature"] == gainset.compute_signature(doc, load_default())


def test_a_push_signs_with_the_default_key_for_a_unit_that_checks_with_it(tmp_path, capsys):
    assert main(["keygen"]) == 0
    key, port = load_default(), free_port()
    path = tmp_path / "g.json"
    path.write_text(gainset.dumps(make_doc(2)))                    # unsigned on disk
    unit = Unit(make_gs(1), setpoint=1.0)
    with open_session(port=port) as s, ZenohLink(unit, s, key=key, log=io.StringIO()), Driver(unit, 0.005):
        assert main(["push", "--node", "1", str(path), "--zenoh-port", str(port)]) == 0
    assert unit.gs.version == 2 and "applied gain set version 2" in capsys.readouterr().out


def test_bench_makes_the_default_key_for_its_run_and_its_unit_applies_the_signed_push(tmp_path, capsys):
    disk = tmp_path / "disk.json"
    assert main(["design", "--r", "0.2", "--alpha", "0.8", "--version", "2", "-o", str(disk)]) == 0
    assert "signature" not in json.loads(disk.read_text()) and load_default() is None
    capsys.readouterr()
    rc = main(["bench", "--json", "--steps", "20", "--version", "1", "-i", "virtual", "--push-at", "8", str(disk),
               "--zenoh-port", str(free_port())])
    out, err = capsys.readouterr()
    report = json.loads(out)
    assert rc == 0 and [(c["ok"], c["applied_at"]) for c in report["changes"]] == [(True, 8)]
    assert load_default() is not None and "note: made a new HMAC key" in err


def test_the_rigs_unit_processes_get_the_rigs_key_file(tmp_path):
    from local_unit.cli import build_parser
    from supervisor import rig, rig_nodes
    cfg = rig.RigConfig(steps=3, bus=("socketcan", "vcan0"), zenoh=(None, None), key_file=str(tmp_path / "k"))
    units, _ = rig_nodes._commands({1: tmp_path / "g.json"}, cfg)
    args = build_parser().parse_args(units[1][3:])
    assert args.key_file == str(tmp_path / "k") and not args.allow_unsigned
