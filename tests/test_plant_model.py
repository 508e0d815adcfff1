"""plant-sim --model (plant_sim.model_args): the plant from flags or a TOML file, checked against an
independent ZOH simulation, on its own and over CAN against a unit designed for another model."""
from __future__ import annotations

import json
import threading
import uuid

import numpy as np
import pytest
import scipy.linalg

from clihelpers import check_refused
from contract import gainset
from local_unit.node import run as run_unit
from local_unit.unit import Unit
from loophelpers import ADC, DAC, paper_doc, paper_gainset
from plant_sim import cli
from planthelpers import virtual_bus
from supervisor.model_file import describe_toml, sopdt_plant

PLANT = {"gain": 1.5, "delay": 4.35, "T1": 2.0, "T2": 0.5, "dt": 0.5}     # 8.7 samples: more than a unit holds
FINE = 20                                                                   # sub-steps per sample: 0.025 s


def toml(tmp_path, name="plant.toml", **over):
    p = {**PLANT, **over}
    path = tmp_path / name
    path.write_text('kind = "sopdt"\nname = "hidden"\n' + "".join(f"{k} = {v!r}\n" for k, v in p.items()))
    return str(path)


def independent_zoh(u, gain, delay, T1, T2, dt):
    """y at the sample instants of K e^(-tau s)/((T1 s + 1)(T2 s + 1)) under u held over each sample.

    Another realisation (controllable canonical form), exact over steps of h = dt / FINE by one matrix
    exponential, the dead time a shift of the input by tau / h steps (tau a multiple of h here).
    """
    h, shift = dt / FINE, round(delay / (dt / FINE))
    assert abs(shift * h - delay) < 1e-12
    a1, a0 = (T1 + T2) / (T1 * T2), 1.0 / (T1 * T2)                 # s^2 + a1 s + a0
    Ac, Bc, Cc = np.array([[0.0, 1.0], [-a0, -a1]]), np.array([0.0, 1.0]), np.array([gain * a0, 0.0])
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2] = Ac, Bc
    E = scipy.linalg.expm(M * h)
    fine_u = np.concatenate([np.zeros(shift), np.repeat(np.asarray(u, float), FINE)])
    x, ys = np.zeros(2), []
    for k in range(len(u) * FINE):
        if k % FINE == 0:
            ys.append(float(Cc @ x))
        x = E[:2, :2] @ x + E[:2, 2] * fine_u[k]
    return np.array(ys)


def args_of(argv):
    args = cli.build_parser().parse_args(argv)
    cli.check_args(args)
    return args


def test_the_toml_plant_follows_the_independent_zoh_simulation_under_a_known_input(tmp_path):
    args = args_of(["--model", toml(tmp_path), "--steps", "1"])
    model = cli.plant_model(args)
    io = cli.build_plants(args, model)[1]
    rng = np.random.default_rng(4)
    counts = rng.integers(io.dac.to_counts(-1.5), io.dac.to_counts(1.5), 80)
    y = []
    for l, c in enumerate(counts):
        y.append(io.plant.output())
        io.apply(l, int(c))
    u = [io.dac.to_value(int(c)) for c in counts]
    assert np.allclose(y, independent_zoh(u, **PLANT), atol=1e-10)
    assert model.A.shape[0] > 8              # longer than a design model may be: a plant's dead time is free


def test_the_sopdt_flags_give_the_same_plant_as_the_file(tmp_path):
    a = cli.plant_model(args_of(["--model", toml(tmp_path)]))
    flags = [x for k, v in PLANT.items() for x in (f"--{k}", repr(v))]
    b = cli.plant_model(args_of(["--model", "sopdt", *flags]))
    assert np.array_equal(a.A, b.A) and np.array_equal(a.B, b.B) and np.array_equal(a.C, b.C)


def test_over_can_the_plant_is_the_files_not_the_gain_sets(tmp_path, capsys):
    """A unit runs the paper's design; the plant node runs the hidden TOML. The ADC counts on the bus are
    the independent simulation of the TOML under the DAC counts the unit sent."""
    channel, steps = f"plant-{uuid.uuid4().hex}", 40
    gs_path = tmp_path / "gs.json"
    gs_path.write_text(gainset.dumps(paper_doc("r1")))
    unit, stop = Unit(paper_gainset("r1"), setpoint=1.0), threading.Event()
    bus = virtual_bus(channel)
    t = threading.Thread(target=run_unit, args=(bus, unit), kwargs=dict(stop=stop, max_samples=steps))
    t.start()
    try:
        rc = cli.main(["--gainset", str(gs_path), "--model", toml(tmp_path), "--steps", str(steps),
                       "-i", "virtual", "-c", channel])
    finally:
        stop.set()
        t.join(5)
        bus.shutdown()
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["plant_sim"]
    assert summary["plant"]["source"] == "file" and summary["plant"]["params"] == PLANT
    recs = list(unit.records)
    assert [r.sample for r in recs] == list(range(steps))
    adc, dac = ADC, DAC
    u = [dac.to_value(r.dac) for r in recs]
    expected = [adc.to_counts(y) for y in independent_zoh(u, **PLANT)]
    assert max(abs(r.adc - e) for r, e in zip(recs, expected)) <= 1 and sum(r.adc != e for r, e in
                                                                            zip(recs, expected)) <= 2
    assert max(r.adc for r in recs) > adc.to_counts(0.5)                            # the loop moved y


def test_without_a_gain_set_the_converters_and_nodes_come_from_the_flags(tmp_path):
    args = args_of(["--model", toml(tmp_path), "--nodes", "3,5", "--y-range", "0", "10", "--adc-bits", "10",
                    "--u-range", "-5", "5", "--dac-bits", "8"])
    plants = cli.build_plants(args, cli.plant_model(args))
    assert sorted(plants) == [3, 5]
    io = plants[3]
    assert (io.adc.bits, io.adc.lo, io.dac.bits) == (10, 0.0, 8) and io.dac.hi == pytest.approx(5.0, abs=0.05)
    assert plants[3].plant is not plants[5].plant


def test_describe_toml_says_the_kind_and_the_params(tmp_path):
    d = describe_toml(toml(tmp_path))
    assert d["kind"] == "sopdt" and d["params"] == PLANT and d["name"] == "hidden"
    ss = tmp_path / "ss.toml"
    ss.write_text("dt = 1.0\nA = [[0.5]]\nB = [1.0]\nC = [1.0]\n")
    assert describe_toml(ss)["kind"] == "state space" and describe_toml(ss)["params"]["A"] == [[0.5]]


def test_sopdt_plant_is_the_design_models_sopdt_when_the_unit_can_hold_it():
    from supervisor.models import sopdt_model
    a, b = sopdt_plant(1.5, 0.8, 2.0, 0.5, 0.5), sopdt_model(1.5, 0.8, 2.0, 0.5, 0.5)
    u = np.sin(np.arange(30))
    xa, xb, outa, outb = np.zeros(a.n), np.zeros(b.n), [], []
    for v in u:
        outa.append(float(a.C[0] @ xa))
        outb.append(float(b.C[0] @ xb))
        xa = a.A @ xa + a.B[:, 0] * v
        xb = b.A @ xb + b.B[:, 0] * v
    assert np.allclose(outa, outb, atol=1e-12)


@pytest.mark.parametrize("flags, text", [
    ([], "expected --gainset FILE or --model sopdt|PATH.toml, found neither"),
    (["--model", "{missing}"], "--model: .*none.toml: expected a readable TOML file"),
    (["--model", "paper"], "--model: paper: expected a readable TOML file"),
    (["--model", "{bad_key}"], "--model: .*bad.toml: expected keys kind, gain, delay, T1, T2, dt .*found no 'delay'"),
    (["--model", "sopdt", "--T1", "-1"], "--model: sopdt: expected delay_s >= 0, T1_s > 0"),
    (["--gain", "2"], "--gain: expected only with --model sopdt, found no --model"),
    (["--model", "{good}", "--delay", "1"], "--delay: expected only with --model sopdt, found --model"),
    (["--model", "sopdt", "--period", "0.5"], "--period: expected the plant model's dt = 1 s, found 0.5 s"),
    (["--model", "{good}", "--gainset", "{gs}", "--adc-bits", "10"],
     "--adc-bits: expected only with --model and no --gainset"),
    (["--model", "sopdt", "--y-range", "1", "1"], "plant-sim: converters: "),
    (["--model", "{dir}"], "--model .*: expected a regular file, found a directory"),
    (["--model", "{nan}"], r"--model: .*nan.toml: A\[0\]\[1\]: expected a finite number, found nan$"),
    (["--model", "{extra}"], r"--model: .*extra.toml: expected keys A, B, C, dt \(and name; or kind = \"sopdt\"\), "
                             r"found unknown key 'foo'$"),
    (["--model", "{huge}"], r"--model: .*huge.toml: sopdt: delay_s: expected a dead time of at most 2000 samples "
                            r"\(MAX_DELAY_SAMPLES\), found 1e\+06 s = 1e\+07 samples of dt_s = 0.1 s"),
])
def test_bad_model_flags_get_one_error_line(tmp_path, capsys, flags, text):
    import re
    (tmp_path / "bad.toml").write_text('kind = "sopdt"\ngain = 1.0\ntau = 1.0\nT1 = 1.0\nT2 = 0.0\ndt = 1.0\n')
    (tmp_path / "nan.toml").write_text("dt = 0.5\nA = [[0.5, nan], [0.0, 0.3]]\nB = [1.0, 0.0]\nC = [1.0, 0.0]\n")
    (tmp_path / "extra.toml").write_text("dt = 0.5\nA = [[0.5]]\nB = [1.0]\nC = [1.0]\nfoo = 1\n")
    (tmp_path / "huge.toml").write_text('kind = "sopdt"\ngain = 1.0\ndelay = 1e6\nT1 = 1.0\nT2 = 0.0\ndt = 0.1\n')
    (tmp_path / "gs.json").write_text(gainset.dumps(paper_doc("r1")))
    files = {"missing": str(tmp_path / "none.toml"), "bad_key": str(tmp_path / "bad.toml"),
             "good": toml(tmp_path), "gs": str(tmp_path / "gs.json"), "dir": str(tmp_path),
             **{k: str(tmp_path / f"{k}.toml") for k in ("nan", "extra", "huge")}}
    argv = [f.format(**files) for f in flags] + ["-i", "virtual", "-c", f"p-{uuid.uuid4().hex}", "--steps", "1",
                                                 "--dac-timeout", "0.01"]
    line = check_refused(cli.main, argv, capsys)
    assert re.search(text, line), line


@pytest.mark.parametrize("gain, delay, T1, T2, dt", [(1.5, 0.0, 2.0, 0.5, 0.5), (-0.7, 0.8, 3.0, 0.0, 0.5),
                                                    (2.0, 2.2, 1.0, 1.0, 0.5), (1.0, 0.3 + 1e-12, 1.5, 1.2, 0.1)])
def test_the_plants_zoh_is_the_design_models_matrices_bit_for_bit_where_the_unit_holds_it(gain, delay, T1, T2, dt):
    """plant_sim.zoh is the plant's copy of supervisor.models.sopdt_model's computation (plant_sim may not
    import the supervisor): the two must not drift apart."""
    from plant_sim.zoh import sopdt_matrices
    from supervisor.models import sopdt_model
    m = sopdt_model(gain, delay, T1, T2, dt)
    A, B, C = sopdt_matrices(gain, delay, T1, T2, dt)
    assert np.array_equal(A, m.A) and np.array_equal(B, m.B) and np.array_equal(C, m.C)


def test_the_plain_reader_reads_a_state_space_plant_and_refuses_bad_shapes_with_a_value_error(tmp_path):
    from plant_sim.model_file import plant_matrices
    good = tmp_path / "ss.toml"
    good.write_text('name = "two"\ndt = 0.5\nA = [[0.5, 0.1], [0.0, 0.3]]\nB = [[1.0], [0.5]]\nC = [[1.0, 0.0]]\n')
    A, B, C, dt, name = plant_matrices(good)
    assert A.shape == (2, 2) and B.shape == (2, 1) and C.shape == (1, 2) and (dt, name) == (0.5, "two")
    for text, match in [("dt = 0.5\nA = [[0.5]]\nB = [1.0, 2.0]\nC = [1.0]\n", r"expected A \(n, n\), B \(n\)"),
                        ("dt = 0.5\nA = [[inf]]\nB = [1.0]\nC = [1.0]\n", r"A\[0\]\[0\]: expected a finite number, found inf"),
                        ("dt = 0.5\nA = [[0.5]]\nB = [nan]\nC = [1.0]\n", r"B\[0\]: expected a finite number, found nan"),
                        ("dt = 0.5\nA = [[0.5]]\nB = [1.0]\nC = [1.0]\nfoo = 1\n",
                         "expected keys A, B, C, dt \\(and name; or kind = \"sopdt\"\\), found unknown key 'foo'"),
                        ("dt = 0.0\nA = [[0.5]]\nB = [1.0]\nC = [1.0]\n", "a finite dt > 0, found dt = 0.0"),
                        ('kind = "sopdt"\ngain = 1\ndelay = 0\nT1 = 0\nT2 = 0\ndt = 1\n', "sopdt: expected delay_s")]:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ValueError, match=match) as info:
            plant_matrices(bad)
        assert str(info.value).startswith(f"{bad}: ")
