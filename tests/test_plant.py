"""The simulated plant's step schedules (plant_sim.plant.step_schedule, schedule_at) and their three readers."""
import numpy as np
import pytest

from loophelpers import ADC, DAC, A, B, C, paper_gainset
from plant_sim.plant import LinearPlant, PlantIO, schedule_at, step_schedule
from supervisor.errors import ModelError
from supervisor.intsim import simulate_integer
from supervisor.models import paper_model
from supervisor.simulate import schedule, simulate


def test_a_number_is_one_step_at_sample_0_and_none_is_no_step():
    assert step_schedule(1.5) == ((0, 1.5),)
    assert step_schedule(None) == ()
    assert schedule_at((), 7) == 0.0


def test_steps_are_sorted_and_each_holds_from_its_sample_on():
    steps = step_schedule([(20, 1.5), (5, 1.0)])
    assert steps == ((5, 1.0), (20, 1.5))
    assert [schedule_at(steps, l) for l in (0, 4, 5, 19, 20, 99)] == [0.0, 0.0, 1.0, 1.0, 1.5, 1.5]


@pytest.mark.parametrize("spec, match", [
    ("high", r"y0: expected a number or \[\(sample, value\), \.\.\.\], found 'high'"),
    ([(0, "high")], r"y0: expected a number or \[\(sample, value\)"),
    ([(-1, 1.0)], r"y0: expected samples >= 0 and finite values, found \(-1, 1.0\)"),
    ([(3, float("nan"))], r"y0: expected samples >= 0 and finite values, found \(3, nan\)"),
    (True, "y0: expected a number"),
])
def test_a_bad_schedule_names_what_was_expected(spec, match):
    with pytest.raises(ValueError, match=match):
        step_schedule(spec, "y0")


def test_the_float_sim_the_integer_sim_and_the_plant_read_one_schedule_alike():
    spec = [(0, 0.5), (6, 1.25)]
    expected = [0.5] * 6 + [1.25] * 6
    assert schedule(spec, 12, "setpoint").tolist() == expected
    sim = simulate(paper_model(), [0.5854, 0.0, 0.5854, 0.31732], [1.0, 0.632, 0.632 ** 2], 12, setpoint=spec)
    assert sim["y0"].tolist() == expected
    ints = simulate_integer(paper_gainset(), A, B, C, ADC, DAC, 12, setpoint=spec)
    assert ints["y0"].tolist() == expected
    io = PlantIO(LinearPlant(A, B, C), ADC, DAC, disturbance=spec)
    assert [io.load(l) for l in range(12)] == expected


def test_the_float_simulation_reports_a_bad_schedule_as_a_model_error():
    with pytest.raises(ModelError, match=r"simulate: disturbance: expected samples >= 0"):
        schedule([(-2, 1.0)], 5, "disturbance")
    assert np.array_equal(schedule(None, 3, "d"), np.zeros(3))
