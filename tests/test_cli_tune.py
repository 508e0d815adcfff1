"""``supervisor tune`` (supervisor.tuner, supervisor.tune_sim): end to end against a plant the tuner never sees.

The plant is a TOML file only the simulated plant node reads; the tuner meets it over the
in-process bus and the unit's Zenoh link. The spec is checked on the measured closed-loop step
(the issue's "Done when": overshoot <= P + 1 %, settling <= 1.2 S), the identification against
the TOML's own numbers. The abort paths leave the unit in auto with its start set (nothing pushed).
"""
import json
import os

import numpy as np
import pytest

from local_unit.staged import Control
from supervisor.cli import main
from supervisor.experiment import ExperimentError, Sample
from supervisor.experiment_io import CanSource, ZenohModeLink
from supervisor.spec import DesignSpec
from supervisor.tune_sim import free_port, sim_rig
from supervisor.tuner import TuneError, TuneSpec, tune, unit_base

SIM = ["--y-range", "-1", "4", "--u-range", "-1", "2", "--sim-period", "0.005"]
BASE = DesignSpec(y_range=(-1.0, 4.0), u_range=(-1.0, 2.0))
TRUTH = {"gain": 1.6, "delay": 0.25, "T1": 1.2, "T2": 0.4, "dt": 0.1}
METRIC_KEYS = {"steady_state_error", "J", "rise_time_s", "settling_time_s", "overshoot_pct", "oscillations"}


def plant(tmp_path, name="plant.toml", **over) -> str:
    p = tmp_path / name
    p.write_text('kind = "sopdt"\n' + "".join(f"{k} = {v!r}\n" for k, v in {**TRUTH, **over}.items()))
    return str(p)


def test_the_done_when_command_needs_no_step_size_and_meets_the_spec(tmp_path, capsys):
    """``supervisor tune --sim --plant that.toml --settling S --overshoot P``, as the issue writes it:
    the step is then a fifth of the unit's output limits (here the --u-range, -1..2), up from 0."""
    S, P = 4.0, 5.0
    trace = tmp_path / "trace.csv"
    code = main(["tune", "--sim", "--plant", plant(tmp_path), "--settling", str(S), "--overshoot", str(P),
                 "--json", "--trace", str(trace), *SIM])
    out = capsys.readouterr().out
    assert code == 0, out
    rep = json.loads(out)
    assert rep["pushed"] is True and rep["robust"]["ok"] is True
    assert rep["measured"]["overshoot_pct"] <= P + 1.0 and rep["measured"]["settling_time_s"] <= 1.2 * S
    assert rep["spec_met"] is True and rep["spec_misses"] == []
    u = sorted({float(line.split(",")[3]) for line in trace.read_text().splitlines()[1:]})
    assert u == pytest.approx([rep["experiment"]["u_prior"], rep["experiment"]["u_prior"] + 0.2 * 3.0])


@pytest.mark.parametrize("flags, recorded", [([], True), (["--step-back"], True), (["--no-step-back"], False)],
                         ids=["default", "step-back", "no-step-back"])
def test_the_step_back_is_recorded_by_default_and_fitted_with_the_step(tmp_path, capsys, flags, recorded):
    S, P = 4.0, 5.0
    trace = tmp_path / "trace.csv"
    code = main(["tune", "--sim", "--plant", plant(tmp_path), "--step-size", "0.5", *flags, "--settling",
                 str(S), "--overshoot", str(P), "--noise", "0.002", "--seed", "5", "--json", "--trace", str(trace),
                 *SIM])
    out = capsys.readouterr().out
    assert code == 0, out
    rep = json.loads(out)
    assert rep["experiment"]["step_back"] is recorded
    u = [float(line.split(",")[3]) for line in trace.read_text().splitlines()[1:]]
    u0 = rep["experiment"]["u_prior"]
    high = [v > u0 + 0.25 for v in u]               # u is the applied DAC count's value: 0.5 to one count
    first, last = high.index(True), len(u) - 1 - high[::-1].index(True)
    assert all(high[first:last + 1]) and not any(high[:first]) and not any(high[last + 1:])
    assert all(abs(v - u0 - 0.5) < 0.01 for v in u[first:last + 1]) and all(v == u0 for v in u[last + 1:])
    if recorded:
        assert len(u) - last > 20                    # the step back, recorded until y settled again
    else:
        assert last == len(u) - 1                    # the record ends with the step's response
    model = rep["identified"]["model"]
    assert abs(model["gain"] / TRUTH["gain"] - 1) <= 0.03
    assert rep["pushed"] is True and rep["measured"]["overshoot_pct"] <= P + 1.0


def _high_runs(trace, u0) -> int:
    """How many separate runs of u above u0 (steps) the trace CSV holds."""
    u = [float(line.split(",")[3]) for line in trace.read_text().splitlines()[1:]]
    high = [v > u0 + 0.25 for v in u]
    return sum(1 for a, b in zip([False] + high, high) if b and not a)


@pytest.mark.parametrize("max_steps", [2, 1])
def test_a_step_response_never_pinned_repeats_the_step_up_to_max_steps_and_warns(tmp_path, capfd, max_steps):
    """A --step-sigma no record reaches: the step and step back repeat --max-steps times in all, the fit takes
    them all (the gain still within 3 %), and tune says the response was not pinned."""
    trace = tmp_path / "trace.csv"
    code = main(["tune", "--sim", "--plant", plant(tmp_path), "--step-size", "0.5", "--settling", "4",
                 "--overshoot", "5", "--noise", "0.002", "--seed", "3", "--step-sigma", "1e-6",
                 "--max-steps", str(max_steps), "--json", "--trace", str(trace), *SIM])
    out, err = capfd.readouterr()
    assert code == 0, err
    rep = json.loads(out)
    e = rep["experiment"]
    assert e["steps"] == max_steps == _high_runs(trace, e["u_prior"]) and e["pinned"] is False
    assert e["samples"] == len(trace.read_text().splitlines()) - 1
    assert rep["identified"]["sigma"]["step"] > 1e-8
    assert abs(rep["identified"]["model"]["gain"] / TRUTH["gain"] - 1) <= 0.03
    assert f"warning: node 1: after {max_steps} step(s) the identified step response is known to 1 sigma" in err
    assert rep["pushed"] is True


def test_a_pinned_first_step_is_not_repeated_and_says_so(tmp_path, capfd):
    trace = tmp_path / "trace.csv"
    code = main(["tune", "--sim", "--plant", plant(tmp_path), "--step-size", "0.5", "--settling", "4",
                 "--overshoot", "5", "--noise", "0.002", "--seed", "3", "--step-sigma", "5", "--json",
                 "--trace", str(trace), *SIM])
    out, err = capfd.readouterr()
    rep = json.loads(out)
    assert code == 0 and rep["experiment"]["steps"] == 1 == _high_runs(trace, rep["experiment"]["u_prior"])
    assert rep["experiment"]["pinned"] is True and rep["identified"]["sigma"]["step"] <= 0.05
    assert "warning" not in err


def dead_plant(tmp_path) -> str:
    """A plant whose output no input reaches (B = 0), in the state-space form."""
    p = tmp_path / "dead.toml"
    p.write_text("dt = 0.1\nA = [[0.9]]\nB = [0.0]\nC = [1.0]\n")
    return str(p)


def test_tune_sim_meets_the_spec_on_a_plant_it_is_never_told(tmp_path, capsys):
    S, P = 4.0, 5.0
    code = main(["tune", "--sim", "--plant", plant(tmp_path), "--step-size", "0.5", "--settling", str(S),
                 "--overshoot", str(P), "--noise", "0.002", "--seed", "3", "--json", "--trace",
                 str(tmp_path / "trace.csv"), *SIM])
    out = capsys.readouterr().out
    assert code == 0, out
    rep = json.loads(out)
    model = rep["identified"]["model"]
    assert abs(model["gain"] / TRUTH["gain"] - 1) <= 0.03
    residence = TRUTH["delay"] + TRUTH["T1"] + TRUTH["T2"]
    assert abs((model["delay"] + model["T1"] + model["T2"]) / residence - 1) <= 0.05
    assert rep["pushed"] is True and isinstance(rep["version"], int) and rep["robust"]["ok"] is True
    assert {"K", "r", "alpha", "poles"} <= set(rep["design"])
    assert METRIC_KEYS <= set(rep["predicted"]) and METRIC_KEYS <= set(rep["measured"])
    m = rep["measured"]
    assert m["overshoot_pct"] <= P + 1.0 and m["settling_time_s"] <= 1.2 * S, m
    header = (tmp_path / "trace.csv").read_text().splitlines()[0]
    assert header == "sample,y0,y,u,faults,t_s"
    # the trace tune wrote is one that `supervisor identify` reads (uniform t_s: no gap at the step)
    assert main(["identify", str(tmp_path / "trace.csv"), "--structure", "sopdt", "--json"]) == 0
    again = json.loads(capsys.readouterr().out)["model"]
    assert abs(again["gain"] / TRUTH["gain"] - 1) <= 0.03


def _rig_tune(path, spec, **rig):
    """Run :func:`tune` on a fresh rig; returns (the unit, the exception or the report)."""
    with sim_rig(path, BASE, period_s=0.005, **rig) as r:
        link = ZenohModeLink(r.session, r.node, r.key)
        state = link.state()
        _, adc, dac, _ = unit_base(state, spec)
        try:
            out = tune(link, CanSource(r.bus, r.node, adc, dac, near=state["sample"]), spec, key=r.key)
        except Exception as exc:                   # noqa: BLE001 - the test inspects it
            out = exc
        return r.unit, out, dac


def test_the_manual_lease_does_not_run_out_while_tune_sim_identifies_and_designs(tmp_path, capfd):
    """The unit counts its lease in samples of the plant's dt, closed 20 times faster than wall time here:
    the lease is scaled so that 5 s still means 5 s of the tuner's silence (it ran out during the design,
    after 50 samples = 0.25 s of wall time)."""
    code = main(["tune", "--sim", "--plant", plant(tmp_path), "--step-size", "0.5", "--settling", "4",
                 "--overshoot", "5", "--lease", "5", "--json", *SIM])
    err = capfd.readouterr().err
    assert code == 0 and "lease ran out" not in err, err


@pytest.mark.parametrize("period, lease, expected", [(0.005, 5.0, 100.0), (0.1, 5.0, 5.0), (0.2, 5.0, 5.0),
                                                    (0.001, 3000.0, 3600.0)])
def test_sim_lease_scales_wall_seconds_to_the_plants_faster_time_never_slower_nor_past_the_maximum(
        period, lease, expected):
    from supervisor.cli.tune import sim_lease
    assert sim_lease(TuneSpec(lease_s=lease), TRUTH["dt"], period).lease_s == pytest.approx(expected)


def _tuned_with_measured(tmp_path, capsys, monkeypatch, **over):
    """``tune --sim --json`` with the closed-loop check's metrics overridden by ``over``: (report, warnings)."""
    import supervisor.tuner as tuner
    from supervisor.closed_loop import closed_loop as real
    monkeypatch.setattr(tuner, "closed_loop", lambda *a: {**real(*a), **over})
    code = main(["tune", "--sim", "--plant", plant(tmp_path), "--settling", "4", "--overshoot", "5", "--json", *SIM])
    out = capsys.readouterr()
    rep = json.loads(out.out)
    assert code == 0 and rep["pushed"] is True
    return rep, [line for line in out.err.splitlines() if line.startswith("warning: ")]   # the unit logs there too


def test_a_measured_step_that_misses_the_spec_is_reported_and_warned_with_the_set_left_pushed(tmp_path, capsys,
                                                                                              monkeypatch):
    """The closed-loop check's metrics stand in for a plant that behaves worse than its model did."""
    rep, warning = _tuned_with_measured(tmp_path, capsys, monkeypatch, overshoot_pct=9.5, settling_time_s=None)
    assert rep["spec_met"] is False
    assert rep["spec_misses"] == ["overshoot 9.5 % (at most 6 %)", "settling none within the run (at most 4.8 s)"]
    assert len(warning) == 1 and warning[0].startswith("warning: node 1: the measured step misses the spec: "
                                                       "overshoot 9.5 %")
    assert warning[0].endswith(f"(version {rep['version']} stays pushed)")


def test_a_miss_measured_through_too_much_noise_is_neither_met_nor_missed_and_says_so(tmp_path, capsys, monkeypatch):
    """The same missed metrics from a noise-limited measurement (the 2 % band under the noise even smoothed):
    spec_met null, a warning that names the noise and --cl-step, not a miss; met through the noise: met."""
    rep, warning = _tuned_with_measured(tmp_path, capsys, monkeypatch, overshoot_pct=9.5, noise_limited=True)
    assert rep["spec_met"] is None and rep["spec_misses"] == ["overshoot 9.5 % (at most 6 %)"]
    assert len(warning) == 1 and "cannot verify the spec: the noise (sigma" in warning[0]
    assert "as measured: overshoot 9.5 % (at most 6 %); a larger --cl-step" in warning[0]
    rep, warning = _tuned_with_measured(tmp_path, capsys, monkeypatch, noise_limited=True)
    assert rep["spec_met"] is True and warning == []


def test_the_human_report_gives_each_metric_to_four_digits_and_says_whether_the_spec_was_met(tmp_path, capsys):
    code = main(["tune", "--sim", "--plant", plant(tmp_path), "--settling", "4", "--overshoot", "5", *SIM])
    out = capsys.readouterr().out.splitlines()
    assert code == 0
    predicted = next(line for line in out if line.startswith("predicted"))
    numbers = [w for w in predicted.replace(",", " ").split() if w[0].isdigit()]
    assert len(numbers) == 3 and all(len(n.replace(".", "").lstrip("0")) <= 4 for n in numbers), predicted
    assert out[-1] == "measured step meets the spec"


def test_tune_node_reaches_a_running_unit_over_its_bus_and_zenoh_port_and_pushes(tmp_path, capsys):
    """The path without --sim: a unit already running (here the rig's threads) on a bus (-i vbus -c CHANNEL)
    and a Zenoh port, the key from --key-file; the report comes back once the bus is shut down."""
    key_file = tmp_path / "key"
    with sim_rig(plant(tmp_path), BASE, period_s=0.005) as r:
        key_file.write_text(r.key.hex())
        code = main(["tune", "--node", str(r.node), "-i", "vbus", "-c", r.channel, "--zenoh-port", str(r.port),
                     "--key-file", str(key_file), "--step-size", "0.5", "--settling", "4", "--overshoot", "5",
                     "--json"])
        out = capsys.readouterr()
        assert code == 0, out.out + out.err
        rep = json.loads(out.out)
        assert rep["pushed"] is True and r.unit.gs.version == rep["version"] > 1
        assert abs(rep["identified"]["model"]["gain"] / TRUTH["gain"] - 1) <= 0.03


def test_tune_node_with_no_unit_answering_says_silent_in_the_json(capsys):
    code = main(["tune", "--node", "3", "-i", "vbus", "-c", "nobody-here", "--zenoh-port", str(free_port()),
                 "--step-size", "0.5", "--settling", "4", "--overshoot", "5", "--timeout", "0.5", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 1 and rep["reason"] == "silent" and rep["pushed"] is False, rep


def test_a_trace_that_cannot_be_written_after_the_experiment_returns_the_unit_to_auto_and_pushes_nothing(tmp_path):
    """/proc passes the up-front check (a directory root may write to) but refuses the file."""
    spec = TuneSpec(step_size=0.5, settling_s=4.0, overshoot_pct=5.0, trace_path="/proc/tune-trace.csv")
    unit, exc, _ = _rig_tune(plant(tmp_path), spec)
    assert isinstance(exc, TuneError) and exc.reason == "trace" and "cannot be written" in str(exc), exc
    assert unit.gs.version == 1 and unit.control is Control.AUTO


def test_tune_node_with_no_unit_answering_is_a_one_line_error_not_a_traceback(capsys):
    code = main(["tune", "--node", "3", "-i", "vbus", "-c", "nobody-here", "--zenoh-port", str(free_port()),
                 "--step-size", "0.5", "--settling", "4", "--overshoot", "5", "--timeout", "0.5"])
    err = capsys.readouterr().err
    assert code != 0 and err.startswith("error: ") and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err


@pytest.mark.parametrize("dead, spec_kw, reason", [
    (False, {"y_limits": (-0.1, 0.5)}, "y-limits"),
    (True, {"max_time_s": 8.0}, "no-response"),
])
def test_a_bad_experiment_leaves_the_unit_at_its_prior_output_in_auto_and_pushes_nothing(tmp_path, dead, spec_kw,
                                                                                        reason):
    spec = TuneSpec(step_size=0.5, settling_s=4.0, overshoot_pct=5.0, **spec_kw)
    unit, exc, dac = _rig_tune(dead_plant(tmp_path) if dead else plant(tmp_path), spec)
    assert isinstance(exc, ExperimentError) and exc.reason == reason, exc
    assert unit.gs.version == 1                                   # the factory set: nothing pushed
    prior = exc.trace.u_prior
    assert unit.control is Control.AUTO and unit.manual.dac == dac.to_counts(prior)


def test_a_spec_the_design_cannot_meet_through_the_converters_is_refused_with_the_design_and_nothing_pushed(tmp_path):
    """S = 12 s, P = 2 % on the TRUTH plant: every pole in the disk, but the predicted step through the unit's
    12-bit converters never settles within 2 % (found from outside: such a set was pushed and measured late)."""
    spec = TuneSpec(step_size=0.5, settling_s=12.0, overshoot_pct=2.0)
    unit, exc, _ = _rig_tune(plant(tmp_path), spec)
    assert isinstance(exc, TuneError) and exc.reason == "spec", exc
    assert "misses the spec through the unit's converters" in str(exc)
    rep = exc.report
    assert rep["pushed"] is False and {"K", "r", "alpha", "poles"} <= set(rep["design"])
    assert METRIC_KEYS <= set(rep["predicted"]) and rep["robust"]["ok"] is True
    assert unit.gs.version == 1 and unit.control is Control.AUTO


def test_a_plant_with_a_dead_time_longer_than_the_unit_holds_runs_and_the_design_is_refused_naming_it(tmp_path,
                                                                                                     capsys):
    """Only the plant reads its file: a dead time of 12 samples runs (plant-sim takes any); the tuner then
    identifies it and refuses to design for it, with the unit's bound (it was refused as a plant file)."""
    code = main(["tune", "--sim", "--plant", plant(tmp_path, delay=1.2), "--step-size", "0.5", "--settling", "8",
                 "--overshoot", "5", "--json", *SIM])
    rep = json.loads(capsys.readouterr().out)
    assert code == 1 and rep["reason"] == "design" and rep["pushed"] is False, rep
    assert "at most 6 samples" in rep["error"]
    assert rep["identified"]["model"]["delay"] == pytest.approx(1.2, abs=0.1)


def test_a_step_that_drives_y_to_the_adc_limit_aborts_as_saturated_and_pushes_nothing(tmp_path, capsys):
    """u up to its limit 2 takes y toward 3.2, past the ADC's top (3): a clipped response would be fitted with
    a wrong gain (found from outside: 6 % off, then pushed)."""
    code = main(["tune", "--sim", "--plant", plant(tmp_path), "--step-size", "10", "--settling", "4", "--overshoot",
                 "5", "--json", "--y-range", "-1", "3", "--u-range", "-1", "2", "--sim-period", "0.002"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 1 and rep["reason"] == "saturated" and rep["pushed"] is False, rep


def test_the_default_step_goes_up_from_the_middle_of_symmetric_output_limits(tmp_path, capsys):
    """u-range -2..2: the limits' middle is 0 up to the DAC's quantisation, and u_prior sits there."""
    trace = tmp_path / "t.csv"
    code = main(["tune", "--sim", "--plant", plant(tmp_path), "--settling", "4", "--overshoot", "5", "--dry-run",
                 "--json", "--trace", str(trace), "--y-range", "-1", "4", "--u-range", "-2", "2",
                 "--sim-period", "0.005"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0, rep
    u0 = rep["experiment"]["u_prior"]
    u = {float(line.split(",")[3]) for line in trace.read_text().splitlines()[1:]}
    assert abs(u0) < 0.01 and max(u) == pytest.approx(u0 + 0.8, abs=0.002) and min(u) == pytest.approx(u0, abs=0.002)


@pytest.mark.parametrize("seed", [8, 3])
def test_a_reverse_acting_plant_rests_under_the_units_start_set_before_the_experiment(tmp_path, capsys, seed):
    """The simulated unit's start set is commissioned with the plant's action (the sign of its gain): with a
    direct-acting set a negative-gain plant was under positive feedback and drifted (found from outside:
    u_prior -1.3..+0.4, or y at the ADC's end before any step)."""
    p = plant(tmp_path, gain=-2.5, delay=0.12, T1=0.4, T2=0.15, dt=0.05)
    code = main(["tune", "--sim", "--plant", p, "--settling", "1.5", "--overshoot", "5", "--noise", "0.03", "--seed",
                 str(seed), "--dry-run", "--json", "--sim-period", "0.005"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and abs(rep["experiment"]["u_prior"]) < 0.5, rep     # a direct-acting set: saturated
    assert abs(rep["identified"]["model"]["gain"] / -2.5 - 1) <= 0.03


def test_the_default_step_of_a_reverse_acting_plant_moves_y_toward_its_larger_room(tmp_path):
    """y rests at 0 in an ADC span of -2..4, the plant's gain is -2.5: the default step (0.8, a fifth of the
    output limits) moves y by 2, so up is the only way with room: u steps down, whatever side of the limits'
    middle the prior output sits (it was chosen by u's room alone, and 1 run in 8 ended saturated at -2)."""
    p = plant(tmp_path, gain=-2.5, delay=0.12, T1=0.4, T2=0.15, dt=0.05)
    trace = tmp_path / "t.csv"
    for seed in (3, 4):
        code = main(["tune", "--sim", "--plant", p, "--settling", "1.5", "--overshoot", "5", "--noise", "0.03",
                     "--seed", str(seed), "--dry-run", "--trace", str(trace), "--sim-period", "0.005"])
        rows = [line.split(",") for line in trace.read_text().splitlines()[1:]]
        u0, us, ys = float(rows[0][3]), [float(r[3]) for r in rows], [float(r[2]) for r in rows]
        assert code == 0 and min(us) == pytest.approx(u0 - 0.8, abs=0.01) and max(us) <= u0 + 0.01
        assert max(ys) > 1.5


def test_a_failed_experiment_still_writes_the_trace_it_recorded(tmp_path):
    trace = tmp_path / "failed.csv"
    spec = TuneSpec(step_size=0.5, settling_s=4.0, overshoot_pct=5.0, y_limits=(-0.1, 0.5), trace_path=str(trace))
    unit, exc, _ = _rig_tune(plant(tmp_path), spec)
    assert isinstance(exc, ExperimentError) and exc.reason == "y-limits"
    rows = trace.read_text().splitlines()
    assert rows[0] == "sample,y0,y,u,faults,t_s" and len(rows) - 1 == len(exc.trace.samples) > 20
    assert max(float(r.split(",")[2]) for r in rows[1:]) > 0.5            # the sample that left the limits


def test_an_unstable_plant_is_refused_before_anything_is_pushed(tmp_path):
    p = tmp_path / "unstable.toml"
    p.write_text("dt = 0.1\nA = [[1.03]]\nB = [0.05]\nC = [1.0]\n")
    spec = TuneSpec(step_size=0.2, settling_s=4.0, overshoot_pct=5.0, y_limits=(-0.5, 3.5), max_time_s=20.0)
    unit, exc, _ = _rig_tune(str(p), spec)
    assert isinstance(exc, Exception) and not isinstance(exc, AssertionError)
    assert "y limits" in str(exc) or "settle" in str(exc), exc
    assert unit.gs.version == 1 and unit.control is Control.AUTO


def test_dry_run_designs_and_reports_but_pushes_nothing(tmp_path):
    spec = TuneSpec(step_size=0.5, settling_s=4.0, overshoot_pct=5.0, dry_run=True)
    unit, rep, _ = _rig_tune(plant(tmp_path), spec)
    assert isinstance(rep, dict), rep
    assert rep["pushed"] is False and rep["measured"] is None and METRIC_KEYS <= set(rep["predicted"])
    assert unit.gs.version == 1 and unit.control is Control.AUTO


@pytest.mark.parametrize("argv, found", [
    (["--step-size", "0.5"], "--node: expected a node id 1..127 (or --sim), found none"),
    (["--node", "1", "--step-size", "0"], "--step-size: expected a finite number other than 0 for --method step, found 0"),
    (["--node", "1", "--step-size", "nan"], "--step-size: expected a finite number other than 0 for --method step, found nan"),
    (["--node", "1", "--method", "relay"], "--relay-amplitude: expected a number > 0"),
    (["--node", "1", "--method", "relay", "--relay-amplitude", "1", "--step-back"],
     "--step-back: expected with --method step only, found --method relay"),
    (["--sim", "--step-size", "1"], "--plant: expected a PATH.toml with --sim, found none"),
    (["--node", "1", "--step-size", "1", "--plant", "x.toml"], "--plant: expected with --sim only"),
    (["--node", "1", "--noise", "-0.1"], "--noise: expected a finite standard deviation >= 0, found -0.1"),
    (["--node", "1", "--noise", "nan"], "--noise: expected a finite standard deviation >= 0, found nan"),
    (["--node", "1", "--sim-period", "-1"], "--sim-period: expected seconds > 0, found -1.0"),
    (["--node", "1", "--sim-period", "0"], "--sim-period: expected seconds > 0, found 0.0"),
    (["--node", "1", "--relay-amplitude", "0.5"], "--relay-amplitude: expected with --method relay only, found "
                                                  "--method step"),
    (["--node", "1", "--relay-hysteresis", "0.1"], "--relay-hysteresis: expected with --method relay only"),
    (["--node", "1", "--r", "1.5", "--alpha", "0.5"], "--r/--alpha: disk |z - 0.5| < 1.5: expected |alpha| + r <= 1"),
    (["--node", "1", "--r", "-0.2", "--alpha", "0"], "--r/--alpha: disk: r: expected a radius r > 0, found -0.2"),
    (["--node", "1", "--r", "0.2", "--alpha", "-0.9"], "expected |alpha| + r <= 1 (inside the unit circle), found 1.1"),
    (["--node", "1", "--r", "0.5"], "--r: expected with --alpha (the two together), found --r alone"),
    (["--node", "1", "--overshoot", "5"], "--overshoot: expected with --settling (the two together)"),
    (["--node", "1", "--r", "0.5", "--alpha", "0.2", "--settling", "3", "--overshoot", "5"],
     "expected either --settling/--overshoot or --r/--alpha, found both"),
    (["--node", "1", "--n-sigma", "-1"], "--n-sigma: expected a finite number of sigmas >= 0, found -1.0"),
    (["--node", "1", "--n-sigma", "inf"], "--n-sigma: expected a finite number of sigmas >= 0, found inf"),
    (["--node", "1", "--trace", "/nonexistent/dir/t.csv"],
     "--trace: expected an existing directory for /nonexistent/dir/t.csv, found no directory /nonexistent/dir"),
    (["--node", "1", "--trace", "/"], "--trace: expected a file to write, found the directory /"),
    (["--node", "1", "--q", "0"], "--q: expected a finite weight > 0, found 0.0"),
    (["--node", "1", "--h", "-1"], "--h: expected a finite weight > 0, found -1.0"),
    (["--node", "1", "--cl-step", "0"], "--cl-step: expected a set-point step > 0, found 0.0"),
    (["--node", "1", "--cl-time", "0"], "--cl-time: expected seconds > 0, found 0.0"),
    (["--node", "1", "--max-time", "nan"], "--max-time: expected seconds > 0, found nan"),
    (["--node", "1", "--seed", "-1"], "--seed: expected an integer >= 0, found -1"),
    (["--node", "1", "--max-steps", "0"], "--max-steps: expected an integer >= 1, found 0"),
    (["--node", "1", "--step-sigma", "0"], "--step-sigma: expected a percentage > 0, found 0.0"),
    (["--node", "1", "--step-sigma", "inf"], "--step-sigma: expected a percentage > 0, found inf"),
    (["--node", "1", "--max-steps", "2", "--no-step-back"],
     "--max-steps: expected with --method step and its step back, found --no-step-back"),
    (["--node", "1", "--method", "relay", "--relay-amplitude", "1", "--step-sigma", "1"],
     "--step-sigma: expected with --method step and its step back, found --method relay"),
])
def test_tune_refuses_bad_flags_with_one_line(argv, found, capsys):
    assert main(["tune", *argv]) == 2
    err = capsys.readouterr().err
    assert found in err and err.startswith("error: ") and err.count("\n") == 1


def test_tune_refuses_a_trace_in_a_directory_it_cannot_write(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as root: every directory is writable")
        assert main(["tune", "--node", "1", "--trace", str(ro / "t.csv")]) == 2
    finally:
        ro.chmod(0o700)
    assert f"--trace: expected a writable directory for {ro / 't.csv'}, found {ro} not writable" in \
        capsys.readouterr().err


def test_tune_refuses_step_back_with_no_step_back(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["tune", "--node", "1", "--step-back", "--no-step-back"])
    assert exc.value.code == 2
    assert "argument --no-step-back: not allowed with argument --step-back" in capsys.readouterr().err


def test_a_bad_sim_period_is_refused_before_any_rig_starts(tmp_path, capsys, monkeypatch):
    import supervisor.tune_sim
    monkeypatch.setattr(supervisor.tune_sim, "sim_rig", lambda *a, **k: pytest.fail("a rig was started"))
    assert main(["tune", "--sim", "--plant", plant(tmp_path), "--step-size", "0.5", "--sim-period", "-1"]) == 2
    assert capsys.readouterr().err == "error: --sim-period: expected seconds > 0, found -1.0\n"


def test_tune_sim_with_a_plant_file_that_cannot_be_read_is_a_one_line_error(tmp_path, capsys):
    assert main(["tune", "--sim", "--plant", str(tmp_path / "none.toml"), "--step-size", "1", *SIM]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "none.toml" in err and err.count("\n") == 1


def test_a_settling_time_the_units_period_cannot_meet_is_refused_before_the_experiment(tmp_path, capsys):
    trace = tmp_path / "trace.csv"
    code = main(["tune", "--sim", "--plant", plant(tmp_path), "--step-size", "0.5", "--settling", "0.05",
                 "--overshoot", "5", "--trace", str(trace), *SIM])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1].startswith("error: ") and "settling_s" in err[-1], err
    assert not trace.exists()                   # no experiment ran: the trace is written after it


def _factory_and_tuned():
    """The sim unit's factory set (a placeholder SOPDT) and a set tuned for plant A (FOPDT 2.2 / 0.35 / 1.6,
    dt 0.1): both of order n = 5, in different states (a second lag there, a dead-time register here)."""
    import dataclasses
    from supervisor.pipeline import build
    from supervisor.spec import ModelSpec
    from supervisor.tune_sim import factory_set
    base = DesignSpec(y_range=(-2.0, 4.0), u_range=(-2.0, 2.0), node=1)
    model = ModelSpec(kind="sopdt", dt_s=0.1, gain=2.2, delay_s=0.35, T1_s=1.6, T2_s=0.0)
    res = build(dataclasses.replace(base, model=model, r=0.176, alpha=0.736, version=2))
    return factory_set(base, 0.1), res


def _handover_outputs(gap: int, n: int = 30) -> list:
    """DAC counts of a loop held in manual at the zero count with y at rest one ADC count above its zero, the
    tuned set switched in at sample 0, auto from sample ``gap`` on (what a push then auto does on the unit)."""
    from local_unit import loop
    gs0, res = _factory_and_tuned()
    s = loop.LoopQ31()
    loop.init(s, gs0)
    adc = gs0.adc_zero + 1
    for _ in range(20):
        loop.track(s, adc, gs0.dac_zero)
    loop.switch(s, res.gainset)
    return [loop.track(s, adc, gs0.dac_zero) if l < gap else loop.step(s, adc) for l in range(n)]


@pytest.mark.parametrize("gap", [1, 2, None])
def test_auto_after_a_push_of_another_model_is_bumpless_at_once_and_after_the_hand_over(gap):
    """The factory set's estimate means nothing in the tuned model's states (its second lag would read as a
    dead-time register: auto one sample after the push kicked the output by 73 counts, and on the rig into a
    limit cycle); the switch re-estimates at the new model's rest, and tune's hand-over (observer_samples in
    manual) gives the observer real samples on top."""
    from supervisor.tuner import observer_samples
    gs0, res = _factory_and_tuned()
    k = observer_samples(res)
    assert res.gainset.n <= k <= res.gainset.n + 2                   # a dead-beat observer: n samples (+1: eig)
    outputs = _handover_outputs(k if gap is None else gap)
    assert max(abs(d - gs0.dac_zero) for d in outputs) <= 2


def test_observer_samples_follow_the_observer_poles():
    from types import SimpleNamespace
    from supervisor.tuner import MAX_HANDOVER, observer_samples
    assert observer_samples(SimpleNamespace(observer_poles=np.zeros(3))) == 3
    assert observer_samples(SimpleNamespace(observer_poles=np.array([0.5, 0.1j]))) == 2 + 10    # 0.5^10 < 1e-3
    assert observer_samples(SimpleNamespace(observer_poles=np.array([1.0]))) == 1 + MAX_HANDOVER


class _Samples:
    """A source of closed samples from ``first`` on (None after ``last``) that counts flushes."""

    def __init__(self, first, last=10 ** 9):
        self.l, self.last, self.flushed = first, last, 0

    def next(self, timeout_s):
        if self.l > self.last:
            return None
        self.l += 1
        return Sample(self.l - 1, 0.0, 0.0)

    def flush(self):
        self.flushed += 1


class _ModeLink:
    def __init__(self, fail=False):
        self.calls, self.fail = [], fail

    def manual(self, u, lease_s):
        if self.fail:
            raise OSError("no ack")
        self.calls.append((u, lease_s))
        return {"ok": True}


def test_the_hand_over_renews_manual_and_returns_once_the_observer_had_its_samples():
    from supervisor.tuner import hand_over
    link, src = _ModeLink(), _Samples(700)
    out = hand_over(link, src, {"ok": True, "sample": 705}, 6, 0.25, TuneSpec(lease_s=7.0))
    assert out == {"at": 705, "samples": 6} and src.l == 712 and src.flushed == 1    # sample 711 = 705 + 6 read
    assert link.calls == [(0.25, 7.0)]


@pytest.mark.parametrize("link, src, found", [(_ModeLink(fail=True), _Samples(0), "stopped answering: no ack"),
                                              (_ModeLink(), _Samples(0, last=3), "no sample for 5 s before auto")])
def test_a_unit_silent_during_the_hand_over_is_reason_silent(link, src, found):
    from supervisor.tuner import hand_over
    with pytest.raises(TuneError, match=found) as exc:
        hand_over(link, src, {"ok": True, "sample": 2}, 5, 0.0, TuneSpec())
    assert exc.value.reason == "silent"


@pytest.mark.parametrize("gain, expected", [(-1.3, -1.0), (2.2, 1.0)])
def test_the_action_of_a_gain_set_is_the_sign_of_its_models_dc_gain(gain, expected):
    import dataclasses
    from supervisor.pipeline import build
    from supervisor.spec import ModelSpec
    from supervisor.tuner import action_of_set
    res = build(dataclasses.replace(BASE, model=ModelSpec(kind="sopdt", dt_s=0.1, gain=gain, T1_s=1.0, T2_s=0.2)))
    assert action_of_set(res.doc) == expected
    assert action_of_set({}) is None and action_of_set({"design": {"model": {"A": "x"}}}) is None
