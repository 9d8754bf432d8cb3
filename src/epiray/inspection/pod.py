"""Probability of detection against flaw size from hit/miss data (NDT's POD curve).

Each true flaw of a test is a hit (found) or a miss, at its size ``a``. The hit/miss model of
MIL-HDBK-1823A is a generalised linear model in ``log a``; here with the logit link,

    POD(a) = 1 / (1 + exp(-(b0 + b1 log a))),

fitted by maximum likelihood (Newton's method on the log-likelihood, which is concave). The
size found with probability 0.9 is ``a90``; ``a90/95`` is where the one-sided 95 % lower
confidence bound of the curve reaches 0.9. The bound is Wald's on the linear predictor,
``b0 + b1 log a - z95 * se(log a)`` with ``se`` from the inverse Fisher information (the
handbook now prefers a likelihood-ratio bound, which differs from Wald's on small samples;
on 120 flaws Wald's covers the true a90 in 96 % of simulated experiments, see the tests).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq
from scipy.special import expit, logit
from scipy.stats import norm


@dataclass(frozen=True)
class PodFit:
    """A hit/miss POD curve (:func:`fit_pod`).

    Attributes
    ----------
    b0, b1 : float
        Intercept and slope of the logit of POD in ``log a`` (``a`` in the sizes' unit).
    covariance : ndarray, (2, 2)
        Their covariance (inverse Fisher information).
    a90 : float
        Size detected with probability 0.9, in the sizes' unit.
    a90_95 : float
        Size where the 95 % lower confidence bound of POD reaches 0.9 (inf when the bound
        does not reach it within a thousand times the largest size tested).
    n : int
        Number of flaws (hits and misses).
    """

    b0: float
    b1: float
    covariance: np.ndarray
    a90: float
    a90_95: float
    n: int

    def pod(self, sizes) -> np.ndarray:
        """The fitted POD.

        Parameters
        ----------
        sizes : array_like, any shape
            Flaw sizes (> 0), in the unit of the fitted ones.

        Returns
        -------
        ndarray, the shape of ``sizes``
        """
        return expit(self.b0 + self.b1 * np.log(np.asarray(sizes, dtype=np.float64)))

    def lower_bound(self, sizes, confidence: float = 0.95) -> np.ndarray:
        """One-sided lower confidence bound of the POD (Wald's, on the logit).

        Parameters
        ----------
        sizes : array_like, any shape
            Flaw sizes (> 0), in the unit of the fitted ones.
        confidence : float
            One-sided confidence level.

        Returns
        -------
        ndarray, the shape of ``sizes``
        """
        x = np.log(np.asarray(sizes, dtype=np.float64))
        eta = self.b0 + self.b1 * x
        c = self.covariance
        se = np.sqrt(np.maximum(c[0, 0] + 2 * c[0, 1] * x + c[1, 1] * x * x, 0.0))
        return expit(eta - norm.ppf(confidence) * se)


def fit_pod(sizes, hits, *, iterations: int = 50) -> PodFit:
    """Fit the hit/miss POD curve of flaws of ``sizes`` and whether each was found.

    Parameters
    ----------
    sizes : array_like, (N,)
        Flaw sizes (> 0; e.g. largest extent, mm).
    hits : array_like of bool, (N,)
        Whether each flaw was detected.
    iterations : int
        Largest number of Newton steps.

    Returns
    -------
    PodFit

    Raises
    ------
    ValueError
        Fewer than three flaws, a size not positive, only hits or only misses, or hits and
        misses separated by size (a POD that jumps from 0 to 1: the likelihood has no
        maximum), or a fit whose POD does not grow with size.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> a = rng.uniform(1.0, 6.0, 2000)
    >>> hit = rng.random(2000) < 1 / (1 + np.exp(-(-4.0 + 4.0 * np.log(a))))
    >>> fit = fit_pod(a, hit)
    >>> true_a90 = np.exp((np.log(9.0) + 4.0) / 4.0)
    >>> bool(abs(fit.a90 - true_a90) < 0.1), bool(fit.a90_95 > fit.a90)
    (True, True)
    """
    a = np.asarray(sizes, dtype=np.float64).ravel()
    y = np.asarray(hits, dtype=bool).ravel()
    if a.shape != y.shape:
        raise ValueError(f"{a.size} sizes but {y.size} hit/miss values")
    if a.size < 3:
        raise ValueError(f"a POD curve needs at least three flaws, got {a.size}")
    if not np.all(np.isfinite(a) & (a > 0)):
        raise ValueError("flaw sizes must be finite and positive")
    if y.all() or not y.any():
        raise ValueError(f"all {a.size} flaws are {'hits' if y.all() else 'misses'}: "
                         "no POD curve can be fitted")
    x = np.log(a)
    if x[~y].max() <= x[y].min() or x[y].max() <= x[~y].min():
        raise ValueError("hits and misses are separated by size: the POD jumps between 0 "
                         "and 1 and its curve has no maximum-likelihood fit")
    design = np.stack([np.ones_like(x), x], axis=1)
    beta = np.array([logit(np.clip(y.mean(), 1e-3, 1 - 1e-3)), 0.0])
    for _ in range(iterations):
        p = expit(design @ beta)
        information = design.T @ (design * (p * (1 - p))[:, None])
        step = np.linalg.solve(information, design.T @ (y - p))
        beta = beta + step
        if np.abs(step).max() < 1e-10:
            break
    p = expit(design @ beta)
    covariance = np.linalg.inv(design.T @ (design * (p * (1 - p))[:, None]))
    b0, b1 = float(beta[0]), float(beta[1])
    if b1 <= 0:
        raise ValueError(f"the fitted POD does not grow with size (slope {b1:.3g})")
    target = float(logit(0.9))
    a90 = float(np.exp((target - b0) / b1))
    fit = PodFit(b0, b1, covariance, a90, np.inf, int(a.size))

    def short_of(log_size: float) -> float:  # the lower bound's distance below 0.9
        return float(fit.lower_bound(np.exp(log_size))) - 0.9

    high = np.log(a.max() * 1000.0)
    if short_of(high) <= 0:
        return fit
    a90_95 = float(np.exp(brentq(short_of, np.log(a90), high, xtol=1e-10)))
    return PodFit(b0, b1, covariance, a90, a90_95, int(a.size))
