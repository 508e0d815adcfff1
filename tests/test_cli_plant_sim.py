"""``plant-sim`` (plant_sim.cli): a run's summary line, and nonsense flags refused in one line, never a hang."""
import json
import os
import uuid

import pytest

from clihelpers import check_refused
from contract import gainset
from loophelpers import paper_doc
from plant_sim import cli


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("plant-sweep")
    out = {"dir": d, "missing": d / "none.json", "fifo": d / "fifo.json",
           "empty": d / "empty.json", "deep": d / "deep.json", "good": d / "good.json", "no_dir": d / "no" / "x.asc",
           "no_model": d / "no-model.json", "unstable": d / "unstable.json"}
    out["good"].write_text(gainset.dumps(paper_doc("r02")))
    os.mkfifo(out["fifo"])
    out["empty"].write_text("")
    out["deep"].write_text("{\"a\": " * 100_000)
    doc = paper_doc("r02")
    del doc["design"]["plant_model"], doc["design"]["model"]
    out["no_model"].write_text(gainset.dumps(gainset.seal(doc)))
    doc = paper_doc("r02")                   # x(l+1) = 2 x(l) + u: doubles every sample, overflows float64
    doc["design"]["plant_model"] = {"A": [[2.0, 0, 0], [0, 0, 0], [0, 0, 0]], "B": [1.0, 0, 0], "C": [1.0, 0, 0],
                                    "dt": 1.0}
    out["unstable"].write_text(gainset.dumps(gainset.seal(doc)))
    return {k: str(v) for k, v in out.items()}


def _argv(files, flags):
    flags = [f.format(**files) for f in flags]
    base = [] if "--gainset" in flags else ["--gainset", files["good"]]
    return [*base, "-i", "virtual", "-c", f"plant-{uuid.uuid4().hex}", "--steps", "2", "--dac-timeout", "0.01",
            *flags]


PLANT_NONSENSE = [
    *[["--dac-timeout", v] for v in ("nan", "inf", "1e300", "0", "-1", "")],
    *[["--period", v] for v in ("nan", "inf", "1e300", "0", "-1", "x")],
    *[["--steps", v] for v in ("0", "-1", "99999999999999999999", "1.5", "")],
    *[["--noise", v] for v in ("nan", "inf", "-1", "1e308", "x")],
    *[["--seed", v] for v in ("-1", "x", "1e3")],
    *[["--nodes", v] for v in ("0", "128", "1,1", "a,b", "", ",")],
    *[["--disturbance", v] for v in ("1:nan", "1:inf", "1:1e308", "x:1", "1", "1:2:3", "", "1e9:1")],
    ["--disturbance=-5:1"], ["--plant-model", "other"], ["-i", "nope"], ["-i", ""], ["-c", ""], ["--bogus"], [],
    *[["--gainset", "{%s}" % f] for f in ("dir", "missing", "fifo", "empty", "deep", "no_model")],
    ["--gainset", "{good}", "--gainset", "{good}"],
    *[["--log", "{%s}" % f] for f in ("dir", "fifo", "no_dir", "good")],
]


@pytest.mark.parametrize("flags", PLANT_NONSENSE, ids=lambda f: " ".join(f) or "none")
def test_nonsense_flags_get_one_error_line_and_a_non_zero_exit_in_bounded_time(flags, files, capsys):
    argv = _argv(files, flags) if flags else []
    check_refused(cli.main, argv, capsys)


@pytest.mark.parametrize("flags, text", [
    (["--dac-timeout", "nan"], "--dac-timeout: expected seconds in (0, 3600], found nan"),
    (["--noise", "1e308"], "--noise (a std within the ADC span): expected a number in [0, 6], found 1e+308"),
    (["--disturbance", "1:1e308"], "--disturbance VALUE (a load within the DAC span): expected a number in [-4, 4]"),
    (["--seed", "-1"], "--seed: expected an integer 0..18446744073709551615, found -1"),
    (["--gainset", "{fifo}"], "fifo.json: expected a regular file, found a FIFO"),
])
def test_the_flags_that_hung_or_crashed_are_refused_by_name(flags, text, files, capsys):
    assert text in check_refused(cli.main, _argv(files, flags), capsys)


def test_a_diverging_plant_ends_in_one_error_line_not_an_overflow_traceback(files, capsys):
    argv = _argv(files, ["--gainset", "{unstable}", "--steps", "1100", "--dac-timeout", "0.001",
                         "--disturbance", "0:1"])
    line = check_refused(cli.main, argv, capsys)
    assert line == "error: plant-sim: the simulated plant diverged (its output left the float range)"


def test_a_lockstep_run_without_a_unit_holds_the_dac_and_prints_its_summary(files, capsys):
    argv = _argv(files, ["--steps", "3", "--noise", "0.01", "--disturbance", "1:0.5", "--seed", "7"])
    assert cli.main(argv) == 0
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])["plant_sim"]
    assert summary["mode"] == "lockstep" and summary["nodes"] == [1]
    assert summary["stats"]["samples"] == 3 and summary["stats"]["missing"] == 3
