"""Figure of a model's frequency response (transmissibility magnitude/phase, apparent mass)."""

from __future__ import annotations

import os

import numpy as np

from bayesfoot._files import atomic_write


def save_figure_atomic(fig, path: str, **kwargs) -> None:
    """Write a matplotlib figure to ``path`` via a temporary file (nothing partial on error)."""
    fmt = os.path.splitext(path)[1].lstrip(".") or "png"
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, **kwargs))


def plot_response(freqs, t, am, outputs, *, title: str, path: str) -> None:
    """Three panels: |T| per output, phase of T [deg], |apparent mass|/(M/2)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    for j, name in enumerate(outputs):
        axes[0].plot(freqs, np.abs(t[:, j]), label=name)
        axes[1].plot(freqs, np.degrees(np.unwrap(np.angle(t[:, j]))), label=name)
    axes[0].set(xlabel="frequency [Hz]", ylabel="|transmissibility| [-]", title=title)
    axes[1].set(xlabel="frequency [Hz]", ylabel="phase [deg]", title="phase")
    axes[2].plot(freqs, np.abs(am), color="k")
    axes[2].set(xlabel="frequency [Hz]", ylabel="|apparent mass| / (M/2) [-]", title="apparent mass")
    axes[0].legend()
    for ax in axes:
        ax.grid(alpha=0.3)
    save_figure_atomic(fig, path, dpi=120)
    plt.close(fig)
