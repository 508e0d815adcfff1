import numpy as np

from supervisor.design import design
from supervisor.models import paper_model
from supervisor.observer import paper_observer_gain
from supervisor.plot import plot_designs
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
