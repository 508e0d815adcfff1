"""PNG figures: designs compared (responses on the left, the z-plane on the right, figure 1), the
demo's bus trace, and an identified model against its data."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_designs", "plot_demo", "plot_fit"]


def _finish(fig, ax_z, path, title) -> None:
    """Dress the z-plane axes, title the figure and write it as a PNG."""
    ax_z.set_aspect("equal")
    ax_z.axhline(0.0, color="grey", lw=0.5)
    ax_z.axvline(0.0, color="grey", lw=0.5)
    ax_z.set_xlabel("Re z")
    ax_z.set_ylabel("Im z")
    ax_z.set_title("controller poles (x), observer poles (o)")
    ax_z.legend(loc="lower left", fontsize=7)
    _save(fig, path, title)


def _save(fig, path, title) -> None:
    """Title the figure (if ``title``), lay it out and write it as a PNG."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=100)
    plt.close(fig)


def _label(design) -> str:
    return f"r={design.r:g}, alpha={design.alpha:g}"


def plot_designs(path, runs, designs, observer_poles=None, title: str | None = None) -> None:
    """Write a PNG: y, y0 (dashed) and u against time per design; the unit circle, each
    design's disk |z - alpha| < r, its controller poles (x) and observer poles (o).

    Parameters
    ----------
    path : str or path-like
        Output PNG file.
    runs : list of dict
        Results of :func:`supervisor.simulate.simulate`, one per design.
    designs : list of Design
    observer_poles : list of array_like, optional
        Observer poles per design (default: each run's ``observer_poles``).
    title : str, optional
    """
    if len(runs) != len(designs):
        raise ValueError(f"plot: expected one run per design, found {len(runs)} runs and {len(designs)} designs")
    if observer_poles is None:
        observer_poles = [run.get("observer_poles", np.array([])) for run in runs]
    fig = plt.figure(figsize=(12, 6))
    ax_y = fig.add_subplot(2, 2, 1)
    ax_u = fig.add_subplot(2, 2, 3, sharex=ax_y)
    ax_z = fig.add_subplot(1, 2, 2)
    theta = np.linspace(0.0, 2.0 * np.pi, 400)
    ax_z.plot(np.cos(theta), np.sin(theta), color="black", lw=0.8, label="unit circle")
    for k, (run, des, obs) in enumerate(zip(runs, designs, observer_poles)):
        color = f"C{k}"
        t = run["t_s"]
        ax_y.step(t, run["y"], where="post", color=color, label=_label(des))
        ax_y.step(t, run["y0"], where="post", color=color, ls="--", lw=0.8)
        ax_u.step(t, run["u"], where="post", color=color)
        ax_z.plot(des.alpha + des.r * np.cos(theta), des.r * np.sin(theta), color=color, ls=":",
                  label=f"disk {_label(des)}")
        ax_z.plot(des.poles.real, des.poles.imag, "x", color=color, ms=9)
        obs = np.asarray(obs, dtype=complex)
        ax_z.plot(obs.real, obs.imag, "o", color=color, mfc="none", ms=8)
    ax_y.set_ylabel("y (y0 dashed)")
    ax_y.legend(loc="best", fontsize=8)
    ax_u.set_ylabel("u")
    ax_u.set_xlabel("t [s]")
    _finish(fig, ax_z, path, title)


def plot_demo(path, report: dict, designs, observer_poles, push_samples=(), dt_s: float = 1.0,
              title: str | None = None) -> None:
    """The demo's figure: y, y0 and u of the bus trace against time with each push marked,
    and the z-plane with every design's disk, controller poles (x) and observer poles (o)."""
    t = np.arange(len(report["y"])) * dt_s
    fig = plt.figure(figsize=(12, 6))
    ax_y = fig.add_subplot(2, 2, 1)
    ax_u = fig.add_subplot(2, 2, 3, sharex=ax_y)
    ax_z = fig.add_subplot(1, 2, 2)
    y = [np.nan if v is None else v for v in report["y"]]
    u = [np.nan if v is None else v for v in report["u"]]
    ax_y.step(t, y, where="post", color="C0", label="y (ADC)")
    ax_y.step(t, report["y0"], where="post", color="black", ls="--", lw=0.8, label="y0")
    ax_u.step(t, u, where="post", color="C1", label="u (DAC)")
    for l in push_samples:
        for ax in (ax_y, ax_u):
            ax.axvline(l * dt_s, color="C3", ls=":", lw=1.2)
        ax_y.annotate("push", (l * dt_s, ax_y.get_ylim()[1]), color="C3", fontsize=8, ha="left", va="top")
    ax_y.set_ylabel("y, y0")
    ax_y.legend(loc="lower right", fontsize=8)
    ax_u.set_ylabel("u")
    ax_u.set_xlabel("t [s]")
    ax_u.legend(loc="lower right", fontsize=8)
    theta = np.linspace(0.0, 2.0 * np.pi, 400)
    ax_z.plot(np.cos(theta), np.sin(theta), color="black", lw=0.8, label="unit circle")
    for k, (des, obs) in enumerate(zip(designs, observer_poles)):
        color = f"C{k + 2}"
        ax_z.plot(des.alpha + des.r * np.cos(theta), des.r * np.sin(theta), color=color, ls=":",
                  label=f"disk {_label(des)}")
        ax_z.plot(des.poles.real, des.poles.imag, "x", color=color, ms=9, label=f"controller {_label(des)}")
        obs = np.asarray(obs, dtype=complex)
        ax_z.plot(obs.real, obs.imag, "o", color=color, mfc="none", ms=8, label=f"observer {_label(des)}")
    _finish(fig, ax_z, path, title)


def plot_fit(path, t, u, y, y_fit, title: str | None = None) -> None:
    """Write a PNG of an identified model against its data: measured y (dots) and the model's
    output (line) above u (held), against time.

    Parameters
    ----------
    path : str or path-like
        Output PNG file.
    t, u, y, y_fit : array_like
        Sample times (s), input, measured output and the model's output
        (:meth:`supervisor.identify.Identified.predict`), equal lengths.
    title : str, optional
    """
    fig, (ax_y, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(9, 6), height_ratios=(2, 1))
    ax_y.plot(t, y, ".", color="C0", ms=4, label="y (data)")
    ax_y.plot(t, y_fit, "-", color="C3", lw=1.5, label="y (model)")
    ax_y.set_ylabel("y")
    ax_y.legend(loc="best", fontsize=8)
    ax_u.step(t, u, where="post", color="C1")
    ax_u.set_ylabel("u")
    ax_u.set_xlabel("t [s]")
    _save(fig, path, title)
