"""Benchmark figures: simulated vs observed speed (paper Fig. 4), attention over time with the
observations under it (Figs. 5 and 6); and the two helpers every figure of the package is
made with: :func:`new_figure` (a matplotlib Figure of its own, never pyplot's state, so a
notebook's backend and open figures are left alone) and :func:`save_png` (written
atomically)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from atd3_sumo.interrupt import write_atomically


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize=(6.4, 4.8), layout=None,
               **subplots):
    """A figure and its axes (``Figure.subplots``), outside pyplot: nothing global (the
    backend, the current figure) changes, and nothing needs closing."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout=layout)
    return fig, fig.subplots(nrows, ncols, **subplots)


def save_png(fig, path: Path, dpi: int = 120) -> Path:
    """Write the figure as a PNG, whole or not at all (a temporary file renamed)."""
    return write_atomically(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))


def plot_speed_traces(path: Path, time_s: np.ndarray, observed_mps: np.ndarray,
                      simulated_mps: dict[str, np.ndarray], title: str) -> Path:
    """Observed speed of one driver and every model's closed-loop speed (Fig. 4)."""
    fig, ax = new_figure(figsize=(9, 4.5))
    ax.plot(time_s, observed_mps, color="k", lw=2.5, label="observed")
    for name, speed in simulated_mps.items():
        ax.plot(time_s, speed, lw=1.2, label=name)
    # a model that runs away leaves the plot instead of flattening every other trace
    ax.set_ylim(0.0, 1.4 * float(np.max(observed_mps)) + 1.0)
    ax.set_xlabel("time since the simulation started, s")
    ax.set_ylabel("follower speed, m/s")
    ax.set_title(title)
    ax.legend(ncol=3, fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_png(fig, path)


def plot_attention_over_time(path: Path, time_s: np.ndarray, beta: np.ndarray,
                             simulated_obs: np.ndarray, observed_obs: np.ndarray,
                             title: str) -> Path:
    """β of every decision as a heat map (Fig. 5) above the driver's observations (Fig. 6).

    ``beta``: (S, T), oldest observation first; ``simulated_obs``: (S, 3) the current
    observation each decision saw in closed loop; ``observed_obs``: (S, 3) the data.
    """
    history = beta.shape[1]
    fig, axes = new_figure(4, 1, figsize=(9, 10), sharex=True, layout="constrained",
                           gridspec_kw={"height_ratios": [1.6, 1, 1, 1]})
    dt = float(time_s[1] - time_s[0])
    # rows: observation age, newest at the top, so a band at the top = attention on now
    image = axes[0].imshow(beta[:, ::-1].T, aspect="auto", origin="upper", cmap="viridis",
                           extent=(time_s[0] - dt / 2, time_s[-1] + dt / 2,
                                   (history - 0.5) * dt, -0.5 * dt))
    axes[0].set_ylabel("observation age, s")
    fig.suptitle(title)
    # on top, so that the heat map keeps the width of the panels it is aligned with
    fig.colorbar(image, ax=axes[0], location="top", shrink=0.5,
                 label=f"attention β (uniform = {1 / history:.2f})")
    labels = ("follower speed V_F, m/s", "relative speed ΔV = V_L − V_F, m/s",
              "gap ΔS, m")
    for k, (ax, label) in enumerate(zip(axes[1:], labels, strict=True)):
        ax.plot(time_s, simulated_obs[:, k], color="tab:blue", label="simulated (model's view)")
        ax.plot(time_s, observed_obs[:, k], color="k", ls="--", lw=1, label="observed")
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    axes[-1].set_xlabel("time since the simulation started, s")
    return save_png(fig, path)
