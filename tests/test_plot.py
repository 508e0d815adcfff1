import numpy as np

from supervisor.design import design
from supervisor.models import paper_model
from supervisor.observer import paper_observer_gain
from supervisor.plot import plot_designs, plot_fit
from supervisor.simulate import simulate


def test_plot_designs_writes_a_png(tmp_path):
    m, f = paper_model(), paper_observer_gain()
    designs = [design(m, r=1.0, alpha=0.0), design(m, r=0.2, alpha=0.8)]
    runs = [simulate(m, d.K, f, 60) for d in designs]
    path = tmp_path / "designs.png"
    plot_designs(path, runs, designs, title="paper (3.2)")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 20_000


def test_plot_designs_accepts_explicit_observer_poles(tmp_path):
    m = paper_model()
    d = design(m)
    run = simulate(m, d.K, paper_observer_gain(), 20)
    path = tmp_path / "one.png"
    plot_designs(path, [run], [d], observer_poles=[np.array([0.1 + 0.1j, 0.1 - 0.1j, 0.0])])
    assert path.stat().st_size > 10_000


def test_plot_fit_writes_a_png_of_data_model_and_input(tmp_path):
    t = np.arange(60) * 0.5
    u = np.where(t >= 5.0, 1.0, 0.0)
    y_fit = np.where(t >= 5.5, 1.0 - np.exp(-(t - 5.5) / 3.0), 0.0)
    y = y_fit + np.random.default_rng(0).normal(0.0, 0.02, len(t))
    path = tmp_path / "fit.png"
    plot_fit(path, t, u, y, y_fit, title="sopdt: fit 97.0 %")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
