"""supervisor.rollout and ``supervisor push`` to many nodes: node lists, per-node files, one result per node."""
import contextlib
import io
import json

import pytest

from contract import gainset
from fieldbus.zenoh_session import open_session
from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink
from supervisor import rollout
from supervisor.cli import main
from zenoh_helpers import Driver, free_port, make_doc, make_gs

KEY = bytes(range(32))


@contextlib.contextmanager
def units(port, versions: dict, key=None):
    """One unit per node (its link on one shared session), each stepped every 5 ms."""
    with contextlib.ExitStack() as stack:
        s = stack.enter_context(open_session(port=port))
        out = {}
        for n, v in versions.items():
            u = Unit(make_gs(v, node=n, key=key), setpoint=1.0)
            stack.enter_context(ZenohLink(u, s, key=key, telemetry_period_s=0.05, log=io.StringIO(), allow_unsigned=key is None))
            stack.enter_context(Driver(u, 0.005))
            out[n] = u
        yield out


def write(tmp_path, doc, name="g.json"):
    p = tmp_path / name
    p.write_text(gainset.dumps(doc))
    return str(p)


@pytest.mark.parametrize("text, nodes", [("1", [1]), ("1,3,5-8", [1, 3, 5, 6, 7, 8]), (" 8 , 2-3,2", [2, 3, 8]),
                                         ("127", [127]), ("1-16", list(range(1, 17)))])
def test_parse_nodes_reads_lists_and_ranges(text, nodes):
    assert rollout.parse_nodes(text) == nodes


@pytest.mark.parametrize("text, match", [("0", "expected ids 1..127"), ("5-3", "found '5-3'"), ("1,,2", "found '1,,2'"),
                                         ("a", "expected node ids and ranges like 1,3,5-8"), ("1-200", "1..127")])
def test_parse_nodes_refuses_nonsense_by_name(text, match):
    with pytest.raises(ValueError, match=match):
        rollout.parse_nodes(text)


def test_one_file_is_retargeted_and_resealed_for_each_node(tmp_path):
    path = write(tmp_path, make_doc(2))
    docs = rollout.documents(path, [1, 4], rollout_read)
    assert docs[1] == make_doc(2)                           # its own node: the document as it is
    assert gainset.parse(docs[4], node=4).version == 2      # another node: sealed again, the checksum holds


def test_a_signed_file_needs_the_key_to_go_to_another_node(tmp_path):
    path = write(tmp_path, make_doc(2, key=KEY))
    with pytest.raises(ValueError, match="signed for node 1: sending it to node 3 needs --key-file"):
        rollout.documents(path, [1, 3], rollout_read)
    docs = rollout.documents(path, [1, 3], rollout_read, key=KEY)
    assert gainset.parse(docs[3], node=3, key=KEY).version == 2


def test_a_folder_gives_each_node_its_own_file_and_names_what_is_missing(tmp_path):
    for n in (2, 5):
        write(tmp_path, make_doc(10 + n, node=n), f"node-{n}.json")
    (tmp_path / "notes.txt").write_text("not a gain set")
    docs = rollout.documents(str(tmp_path), None, rollout_read)
    assert {n: d["version"] for n, d in docs.items()} == {2: 12, 5: 15}
    assert list(rollout.documents(str(tmp_path), [5], rollout_read)) == [5]
    with pytest.raises(ValueError, match=r"expected a gain set for node\(s\) 3, found files for 2, 5"):
        rollout.documents(str(tmp_path), [2, 3], rollout_read)
    write(tmp_path, make_doc(20, node=5), "again.json")
    with pytest.raises(ValueError, match="found two for node 5"):
        rollout.documents(str(tmp_path), None, rollout_read)


def rollout_read(path):
    from supervisor.cli.push import read_doc
    return read_doc(path)


def test_push_many_reports_each_node_and_a_node_without_a_unit(tmp_path):
    port = free_port()
    with units(port, {1: 1, 2: 1, 3: 5}) as us, open_session(port=port) as s:
        docs = {n: make_doc(3, node=n) for n in (1, 2, 3, 9)}
        acks = rollout.push_many(s, docs, timeout_s=1.0)
    assert [acks[n]["ok"] for n in (1, 2, 3, 9)] == [True, True, False, False]
    assert acks[3]["reason"] == "replay" and acks[9]["reason"] == "link" and "no unit answered on node 9" in acks[9]["message"]
    assert [us[n].gs.version for n in (1, 2, 3)] == [3, 3, 5]


def test_push_to_a_node_list_prints_every_node_and_exits_0_only_when_all_applied(tmp_path, capsys):
    port = free_port()
    path = write(tmp_path, make_doc(4))
    with units(port, {1: 1, 3: 1, 5: 1, 6: 1}) as us:
        assert main(["push", "--node", "1,3,5-6", path, "--zenoh-port", str(port)]) == 0
        out = capsys.readouterr().out
        assert all(f"node {n} applied gain set version 4 at sample" in out for n in (1, 3, 5, 6))
        assert "all 4 nodes applied the gain set" in out and all(u.gs.version == 4 for u in us.values())
        us[5].gs = make_gs(9, node=5)                 # node 5 now runs a newer set: it refuses version 5
        rc = main(["push", "--node", "1,3,5-6", write(tmp_path, make_doc(5), "g5.json"), "--zenoh-port", str(port)])
        out, err = capsys.readouterr()
    assert rc == 1 and "node 5 did not apply the gain set: replay" in out
    assert err.count("\n") == 1 and err.startswith("error: 1 of 4 nodes failed (5); stopped in the push to the rest")
    assert [us[n].gs.version for n in (1, 3, 6)] == [5, 5, 5]


def test_push_a_folder_to_every_node_it_has_a_file_for(tmp_path, capsys):
    port = free_port()
    folder = tmp_path / "sets"
    folder.mkdir()
    for n in (2, 7):
        write(folder, make_doc(30 + n, node=n), f"unit{n}.json")
    with units(port, {2: 1, 7: 1}) as us:
        assert main(["push", str(folder), "--zenoh-port", str(port)]) == 0
    assert (us[2].gs.version, us[7].gs.version) == (32, 37)
    assert "all 2 nodes applied" in capsys.readouterr().out


@pytest.mark.parametrize("argv, match", [
    (["--node", "1,x"], "--node: expected node ids and ranges"),
    (["--node", "1,2", "--canary", "2"], r"--canary: expected 0 <= K < the number of nodes \(2\), found 2"),
    (["--node", "1,2", "--canary", "1", "--soak", "0"], r"--soak: expected seconds in \(0, 3600\], found 0.0"),
    ([], "--node: expected the node"),
])
def test_push_to_many_refuses_bad_flags_in_one_line(tmp_path, capsys, argv, match):
    assert main(["push", write(tmp_path, make_doc(2)), "--zenoh-port", str(free_port()), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ")
    import re
    assert re.search(match, err), err


def test_status_shows_sixteen_units_as_one_table(capsys):
    port = free_port()
    with units(port, {n: n for n in range(1, 17)}):
        rc = main(["status", "--zenoh-port", str(port), "--wait", "3"])
        table = capsys.readouterr().out.splitlines()
        assert main(["status", "--json", "--zenoh-port", str(port), "--wait", "3"]) == 0
        rows = json.loads(capsys.readouterr().out)["units"]
    assert rc == 0 and table[0].split()[:3] == ["node", "status", "alive"] and len(table) == 17
    assert [r["node"] for r in rows] == list(range(1, 17)) and all(r["status"] == "ok" for r in rows)
    assert [int(line.split()[0]) for line in table[1:]] == list(range(1, 17))
    assert [r["version"] for r in rows] == list(range(1, 17))


def test_watch_shows_sixteen_units_as_one_table():
    from supervisor.cli.watch import watch
    port = free_port()
    with units(port, {n: 1 for n in range(1, 17)}), open_session(port=port) as s:
        out = io.StringIO()
        seen = watch(s, duration=0.8, period=0.3, width=8, out=out, tty=False)
    last = out.getvalue().split("t=")[-1].splitlines()[1:]
    assert seen == 16 and last[0].split()[:2] == ["node", "sample"] and len(last) == 17
    assert [int(row.split()[0]) for row in last[1:]] == list(range(1, 17))
