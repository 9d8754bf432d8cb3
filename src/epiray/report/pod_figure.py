"""The probability-of-detection figure of NDT: hit/miss data against flaw size, the fitted
POD curve with its 95 % lower bound, and a90 and a90/95 marked (one panel per group)."""

from __future__ import annotations

import textwrap
from collections.abc import Mapping

import numpy as np

from ..inspection.pod import fit_pod


def pod_figure(groups: Mapping[str, tuple], *, unit: str = "mm", bins: int = 6):
    """Draw one POD panel per group of hit/miss data.

    Each panel shows the hits (at 1) and misses (at 0) as ticks, the fraction found in
    ``bins`` bands of equal count with its number of flaws, the curve fitted by
    :func:`~epiray.inspection.pod.fit_pod` and its one-sided 95 % lower bound, and a90 and
    a90/95. Where no curve can be fitted the panel says why.

    Parameters
    ----------
    groups : mapping of str to (sizes, hits)
        Panel title -> flaw sizes (N,) (> 0, in ``unit``) and whether each was found (N,).
    unit : str
        The sizes' unit, for the axis label.
    bins : int
        Number of size bands of the empirical fractions.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> a = rng.uniform(1.0, 6.0, 300)
    >>> hit = rng.random(300) < 1 / (1 + np.exp(-(-4.0 + 4.0 * np.log(a))))
    >>> fig = pod_figure({"pores": (a, hit)})
    >>> len(fig.axes)
    1
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    if not groups:
        raise ValueError("pod_figure: no group of hit/miss data to draw")
    fig = Figure(figsize=(5.2 * len(groups), 4.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(groups)))
    for ax, (title, (sizes, hits)) in zip(axes, groups.items(), strict=True):
        a = np.asarray(sizes, dtype=np.float64).ravel()
        y = np.asarray(hits, dtype=bool).ravel()
        _draw_panel(ax, a, y, bins)
        ax.set_title(f"{title}: {int(y.sum())} of {y.size} found")
        ax.set_xlabel(f"flaw size ({unit})")
        ax.set_ylabel("probability of detection")
        ax.set_ylim(-0.08, 1.08)
        ax.grid(alpha=0.3)
    return fig


def _draw_panel(ax, a: np.ndarray, y: np.ndarray, bins: int) -> None:
    """Hits, misses, band fractions and (when it can be fitted) the curve, on one axis."""
    jitter = np.random.default_rng(0).uniform(-0.025, 0.025, a.size)  # ticks apart, seeded
    ax.plot(a[y], 1.0 + jitter[y], "|", color="tab:green", ms=8, alpha=0.6, label="hit")
    ax.plot(a[~y], jitter[~y], "|", color="tab:red", ms=8, alpha=0.8, label="miss")
    order = np.argsort(a)
    for band in np.array_split(order, min(bins, max(a.size // 5, 1))):
        if band.size:
            ax.plot(np.median(a[band]), y[band].mean(), "o", color="black", ms=5)
            ax.annotate(str(band.size), (np.median(a[band]), y[band].mean()),
                        xytext=(0, -12), textcoords="offset points", ha="center",
                        fontsize=7)
    ax.plot([], [], "o", color="black", ms=5, label="fraction found (flaws in band)")
    ax.axhline(0.9, color="grey", lw=0.8, ls=":")
    try:
        fit = fit_pod(a, y)
    except ValueError as error:
        ax.text(0.5, 0.55, "no POD curve:\n" + textwrap.fill(str(error), 45),
                transform=ax.transAxes, ha="center", va="center", fontsize=8)
        ax.legend(loc="lower right", fontsize=7)
        return
    grid = np.linspace(a.min(), a.max(), 200)
    ax.plot(grid, fit.pod(grid), "-", color="tab:blue", label="POD (hit/miss fit)")
    ax.plot(grid, fit.lower_bound(grid), "--", color="tab:blue", lw=1.0,
            label="95 % lower bound")
    ax.axvline(fit.a90, color="tab:blue", lw=0.8)
    text = f"a90 {fit.a90:.2f}"
    if np.isfinite(fit.a90_95) and fit.a90_95 <= a.max():
        ax.axvline(fit.a90_95, color="tab:blue", lw=0.8, ls="--")
        text += f"\na90/95 {fit.a90_95:.2f}"
    elif np.isfinite(fit.a90_95):
        text += f"\na90/95 {fit.a90_95:.1f} (beyond the sizes tested)"
    else:
        text += "\na90/95 not reached"
    ax.text(0.97, 0.55, text, transform=ax.transAxes, ha="right", fontsize=8)
    ax.legend(loc="lower right", fontsize=7)
