"""The unit's store of the last accepted gain set (local_unit.store), alone and written by the link."""
import json
import os
import stat
import sys
import threading

import pytest

from contract import gainset
from contract.errors import GainSetError
from fieldbus.zenoh_session import open_session
from local_unit import store as store_mod
from local_unit.cli import main as local_unit_main
from local_unit.store import Store, startup_gainset, write_atomic
from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink
from supervisor import link as sl
from zenoh_helpers import free_port, make_doc, make_gs, plant_io, step, wait_until

KEY = bytes(range(32))


def _file(tmp_path, name, doc):
    p = tmp_path / name
    p.write_text(gainset.dumps(doc))
    return str(p)


def test_save_then_load_round_trips_the_sealed_document(tmp_path):
    st = Store(tmp_path / "store.json")
    assert st.load() is None
    doc = make_doc(4)
    st.save(doc)
    assert st.load(node=1).checksum == doc["checksum"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["store.json", "store.json.floor"]   # no temp file left


def test_a_failed_write_leaves_the_old_store_and_no_temp_file(tmp_path, monkeypatch):
    st = Store(tmp_path / "store.json")
    st.save(make_doc(4))

    def boom(src, dst):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(store_mod.os, "replace", boom)
    with pytest.raises(OSError, match="No space"):
        st.save(make_doc(5))
    assert st.load().version == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["store.json", "store.json.floor"]


def test_write_atomic_fsyncs_the_file_and_its_directory(tmp_path, monkeypatch):
    synced = []
    real = os.fsync
    monkeypatch.setattr(store_mod.os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    write_atomic(tmp_path / "x", b"data")
    assert len(synced) == 2 and (tmp_path / "x").read_bytes() == b"data"


def test_corrupt_store_is_reported_in_one_line_and_the_unit_starts_from_its_configured_file(tmp_path, capsys):
    conf = _file(tmp_path, "g.json", make_doc(2))
    bad = tmp_path / "store.json"
    bad.write_text(gainset.dumps(make_doc(9))[:120])                    # truncated by a crash
    gs = startup_gainset(conf, str(bad), node=1)
    err = capsys.readouterr().err
    assert gs.version == 2
    assert len(err.strip().splitlines()) == 1 and "stored gain set ignored" in err


@pytest.mark.parametrize("doc,key,reason", [
    (make_doc(9, node=2), None, "for node 2"),
    (make_doc(9), KEY, "signature"),
    (dict(make_doc(9), checksum="sha256:" + "0" * 64), None, "checksum"),
])
def test_a_stored_set_that_fails_its_checks_falls_back_to_the_configured_file(tmp_path, capsys, doc, key, reason):
    conf = _file(tmp_path, "g.json", make_doc(2, key=KEY))
    stored = _file(tmp_path, "store.json", doc)
    assert startup_gainset(conf, stored, node=1, key=key).version == 2
    assert reason in capsys.readouterr().err


def test_the_newer_of_configured_file_and_store_wins(tmp_path):
    stored = _file(tmp_path, "store.json", make_doc(5))
    assert startup_gainset(_file(tmp_path, "old.json", make_doc(3)), stored).version == 5
    assert startup_gainset(_file(tmp_path, "new.json", make_doc(7)), stored).version == 7
    assert startup_gainset(None, stored).version == 5


def test_no_configured_file_and_no_store_is_a_one_line_error(tmp_path):
    with pytest.raises(GainSetError, match="expected --gainset FILE"):
        startup_gainset(None, str(tmp_path / "none.json"))


def test_the_unit_restarts_from_the_set_stored_after_a_push(tmp_path):
    conf, path, port = _file(tmp_path, "g.json", make_doc(1)), tmp_path / "store.json", free_port()
    unit, io = Unit(startup_gainset(conf, path), setpoint=1.0), plant_io()
    saved_by = []
    st = Store(path)
    real_save = st.save
    st.save = lambda doc: (saved_by.append(threading.current_thread().name), real_save(doc))
    with open_session(port=port) as us, ZenohLink(unit, us, store=st, allow_unsigned=True), \
            open_session(port=port) as sup:
        with sl.send_gainset(sup, 1, make_doc(2, design="r02")) as pend:
            wait_until(lambda: unit.inbox.qsize(), 5, "the set to be staged")
            assert not path.exists()                     # not stored before the loop applied it
            step(unit, io, 0)
            ack = pend.wait(5.0)
    assert ack["ok"] and ack["stored"] is True
    assert saved_by == ["zenoh-link-1"]                  # the link thread, not the loop's
    restarted = Unit(startup_gainset(conf, path), setpoint=1.0)
    assert restarted.gs.version == 2 and restarted.gs.checksum == unit.gs.checksum


def test_a_store_that_cannot_be_written_still_acks_but_says_stored_false(tmp_path, capsys):
    port = free_port()
    unit, io = Unit(make_gs(1), setpoint=1.0), plant_io()
    with open_session(port=port) as us, ZenohLink(unit, us, store=Store(tmp_path / "no" / "dir.json"),
                                                      allow_unsigned=True), \
            open_session(port=port) as sup:
        with sl.send_gainset(sup, 1, make_doc(2)) as pend:
            wait_until(lambda: unit.inbox.qsize(), 5, "the set to be staged")
            step(unit, io, 0)
            ack = pend.wait(5.0)
    assert ack["ok"] and ack["stored"] is False and unit.gs.version == 2
    assert "not written" in capsys.readouterr().err


# -- the replay floor survives a damaged store; stale temp files go at start (issue 9, defect 5) --------

def test_save_keeps_the_highest_version_ever_saved_in_a_floor_file_beside_the_store(tmp_path):
    st = Store(tmp_path / "store.json")
    assert st.floor() == 0
    st.save(make_doc(4))
    st.save(make_doc(7))
    assert st.floor() == 7 and st.load().version == 7
    assert json.loads((tmp_path / "store.json.floor").read_text())["replay_floor"] == 7


def test_a_damaged_store_keeps_the_floor_and_says_so_in_one_line(tmp_path, capsys):
    conf, path = _file(tmp_path, "g.json", make_doc(2)), tmp_path / "store.json"
    Store(path).save(make_doc(9))
    path.write_text(path.read_text()[:120])                            # damaged after it was written
    gs = startup_gainset(conf, str(path), node=1)
    err = capsys.readouterr().err.strip().splitlines()
    assert gs.version == 2 and Store(path).floor() == 9
    assert len(err) == 1 and "stored gain set ignored" in err[0] and "replay floor stays at version 9" in err[0]


def test_a_damaged_store_without_a_floor_file_says_the_floor_is_lost(tmp_path, capsys):
    conf, path = _file(tmp_path, "g.json", make_doc(2)), tmp_path / "store.json"
    path.write_text(gainset.dumps(make_doc(9))[:120])                  # a store from before the floor file
    assert startup_gainset(conf, str(path), node=1).version == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no replay floor survives" in err and str(path) + ".floor" in err


def test_a_damaged_floor_file_falls_back_to_the_stored_sets_version_loudly(tmp_path, capsys):
    path = tmp_path / "store.json"
    st = Store(path)
    st.save(make_doc(6))
    (tmp_path / "store.json.floor").write_text('{"replay_floor": 99, "checksum": "sha256:00"}')
    assert st.floor(log=sys.stderr) == 6
    assert "replay floor file" in capsys.readouterr().err
    assert Store(tmp_path / "legacy.json").floor() == 0
    _file(tmp_path, "legacy.json", make_doc(5))                      # written before there was a floor file
    assert Store(tmp_path / "legacy.json").floor() == 5


def test_the_link_refuses_versions_up_to_the_floor_of_a_damaged_store(tmp_path):
    path, port = tmp_path / "store.json", free_port()
    Store(path).save(make_doc(9))
    path.write_text("{")
    unit = Unit(make_gs(2), setpoint=1.0)
    with open_session(port=port) as us, ZenohLink(unit, us, store=Store(path), allow_unsigned=True), open_session(port=port) as sup:
        ack = sl.push(sup, 1, make_doc(5), timeout_s=5.0)
    assert (ack["ok"], ack["reason"]) == (False, "replay")
    assert "replay floor 9" in ack["message"] and unit.gs.version == 2


def test_write_atomic_uses_one_fixed_temp_name_per_file(tmp_path, monkeypatch):
    seen = []
    real = os.replace
    monkeypatch.setattr(store_mod.os, "replace", lambda src, dst: (seen.append(os.path.basename(src)), real(src, dst)))
    for data in (b"one", b"two"):
        write_atomic(tmp_path / "x.json", data)
    assert seen == [".x.json.tmp", ".x.json.tmp"]


def test_stale_temp_files_of_a_killed_write_are_removed_at_start(tmp_path, capsys):
    path = tmp_path / "store.json"
    Store(path).save(make_doc(3))
    stale = [".store.json.tmp", ".store.json.floor.tmp", ".store.json.k3j_9xzq.tmp"]   # the last: older naming
    for name in stale + [".other.json.tmp", "store.json.tmp.keep"]:
        (tmp_path / name).write_bytes(b"\0" * 1000)
    assert startup_gainset(None, str(path)).version == 3
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == [".other.json.tmp", "store.json", "store.json.floor", "store.json.tmp.keep"]
    assert "stale temp file" in capsys.readouterr().err


def test_save_fsyncs_both_files_and_the_directory(tmp_path, monkeypatch):
    synced = []
    real = os.fsync
    monkeypatch.setattr(store_mod.os, "fsync", lambda fd: (synced.append(os.fstat(fd).st_mode), real(fd)))
    Store(tmp_path / "store.json").save(make_doc(3))
    assert [stat.S_ISDIR(m) for m in synced] == [False, True, False, True]     # floor, dir, store, dir


def test_reset_replay_floor_moves_the_stored_set_aside_and_drops_the_floor(tmp_path, capsys):
    conf, path = _file(tmp_path, "g.json", make_doc(2)), tmp_path / "store.json"
    Store(path).save(make_doc(10 ** 15))                              # a version no clock will reach
    assert local_unit_main(["--reset-replay-floor", str(path)]) == 0
    out = capsys.readouterr().out
    assert "version 1000000000000000" in out and out.count("\n") == 1
    assert Store(path).floor() == 0 and (tmp_path / "store.json.reset").exists()
    assert startup_gainset(conf, str(path)).version == 2
    assert local_unit_main(["--reset-replay-floor", str(tmp_path / "none.json")]) == 2
    assert capsys.readouterr().err.startswith("error: ")
