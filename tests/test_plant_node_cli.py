"""plant-sim's command line (plant_sim.cli): a lockstep run against units and its summary, one-line errors."""
import json
import threading
import uuid

from contract import gainset
from local_unit.node import run as run_unit
from local_unit.unit import Unit
from loophelpers import paper_doc, paper_gainset
from plant_sim import cli
from planthelpers import integer_reference, virtual_bus


def _write(tmp_path, doc, name="gs.json"):
    path = tmp_path / name
    path.write_text(gainset.dumps(doc))
    return str(path)


def test_plant_sim_cli_runs_lockstep_against_a_unit_and_prints_a_summary(tmp_path, capsys):
    channel = f"plant-{uuid.uuid4().hex}"
    stop = threading.Event()
    units = {n: Unit(paper_gainset("r1", node=n), setpoint=1.0) for n in (1, 2)}
    buses = {n: virtual_bus(channel) for n in units}
    threads = [threading.Thread(target=run_unit, args=(buses[n], u), kwargs=dict(stop=stop, max_samples=30))
               for n, u in units.items()]
    for t in threads:
        t.start()
    try:
        rc = cli.main(["--gainset", _write(tmp_path, paper_doc("r1")), "--nodes", "1,2", "--steps", "30",
                       "--noise", "0.01", "--seed", "2", "--disturbance", "12:0.25", "-i", "virtual", "-c", channel])
    finally:
        stop.set()
        for t in threads:
            t.join(5)
        for b in buses.values():
            b.shutdown()
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["plant_sim"]
    assert summary["mode"] == "lockstep" and summary["nodes"] == [1, 2] and summary["stats"]["missing"] == 0
    ref = integer_reference("r1", 30, noise_std=0.01, seed=2, disturbance=[(12, 0.25)])
    for u in units.values():
        assert [r.dac for r in u.records] == ref["dac"].tolist()


def test_plant_sim_cli_names_a_gain_set_without_a_model(tmp_path, capsys):
    doc = paper_doc("r1")
    doc["design"] = {}
    path = _write(tmp_path, gainset.seal(doc))
    assert cli.main(["--gainset", path, "-i", "virtual", "-c", "x"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and path in err and "expected design.plant_model or design.model" in err
    assert err.count("\n") == 1


def test_plant_sim_cli_rejects_a_bad_disturbance(tmp_path, capsys):
    assert cli.main(["--gainset", _write(tmp_path, paper_doc("r1")), "--disturbance", "ten"]) == 2
    assert "expected SAMPLE:VALUE (e.g. 20:0.5), found 'ten'" in capsys.readouterr().err


def test_plant_sim_cli_rejects_a_corrupt_gain_file(tmp_path, capsys):
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    assert cli.main(["--gainset", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "expected a JSON object" in err


def test_plant_sim_cli_needs_one_node_per_gain_set(tmp_path, capsys):
    a, b = _write(tmp_path, paper_doc("r1", node=1), "a.json"), _write(tmp_path, paper_doc("r1", node=2), "b.json")
    assert cli.main(["--gainset", a, "--gainset", b, "--nodes", "1,2,3"]) == 2
    assert "--nodes: expected 2 ids (one per --gainset), found 3" in capsys.readouterr().err
