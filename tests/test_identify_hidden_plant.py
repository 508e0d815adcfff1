"""A plant the tuner is never told: a TOML only the plant node reads (``bench --plant``), identified from the
trace recorded on the bus, designed for by the (settling, overshoot) rule, and the new design benched on it."""
from __future__ import annotations

import uuid

import numpy as np
import pytest

from supervisor import rig
from supervisor.identify import identify
from supervisor.identify_fit import unit_response
from supervisor.pipeline import build
from supervisor.spec import DesignSpec, ModelSpec
from supervisor.tuning import design_from_fit

HIDDEN = {"gain": 1.4, "delay": 1.6, "T1": 2.5, "T2": 0.7, "dt": 1.0}


@pytest.fixture(scope="module")
def hidden(tmp_path_factory):
    path = tmp_path_factory.mktemp("hidden") / "hidden.toml"
    path.write_text('kind = "sopdt"\n' + "".join(f"{k} = {v!r}\n" for k, v in HIDDEN.items()))
    return str(path)


def bench(res, plant, steps):
    return rig.run(res, rig.RigConfig(steps=steps, bus=("vbus", f"hidden-{uuid.uuid4().hex}"), plant=plant))


@pytest.fixture(scope="module")
def identified(hidden):
    """A first design for the paper's plant (3.1), run on the hidden plant; the recorded trace identified."""
    first = build(DesignSpec(model=ModelSpec(kind="sopdt"), r=0.5, alpha=0.4, version=1))
    report = bench(first, hidden, 80)
    assert report["exact"] is True
    return identify(1.0, report["u"], report["y"])


def test_the_hidden_plant_is_identified_from_the_bus_trace_within_the_tolerances(identified):
    i, h = identified, HIDDEN
    assert i.gain == pytest.approx(h["gain"], rel=0.03)
    assert i.delay + i.T1 + i.T2 == pytest.approx(h["delay"] + h["T1"] + h["T2"], rel=0.05)
    n = 40
    truth = h["gain"] * unit_response(1.0, np.ones(n), h["delay"], h["T1"], h["T2"])
    fitted = i.gain * unit_response(1.0, np.ones(n), i.delay, i.T1, i.T2)
    assert np.max(np.abs(fitted - truth)) <= 0.03 * h["gain"]
    for k in ("gain", "delay", "T1", "T2"):
        assert abs(getattr(i, k) - h[k]) <= 3.0 * i.sigma[k], k


@pytest.mark.parametrize("settling, overshoot", [(8.0, 5.0), (12.0, 2.0), (6.0, 10.0)])
def test_the_design_from_the_fit_meets_the_spec_when_benched_on_the_hidden_plant(hidden, identified, settling,
                                                                                   overshoot):
    tuned = design_from_fit(identified, DesignSpec(version=2), settling_s=settling, overshoot_pct=overshoot)
    assert tuned.robust.ok
    report = bench(tuned.result, hidden, 60)
    m = report["metrics"]
    assert report["exact"] is True and report["plant"]["params"] == HIDDEN
    assert m["overshoot_pct"] <= overshoot + 1.0 and m["settling_time_s"] <= 1.2 * settling, m
    assert m["settling_time_s"] == pytest.approx(tuned.predicted["settling_time_s"], abs=1.0)   # as predicted
