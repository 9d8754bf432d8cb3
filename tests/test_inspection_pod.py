"""The hit/miss POD curve: recovery of a known curve, coverage of a90/95, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from epiray.inspection.pod import fit_pod

B0, B1 = -4.0, 4.0  # POD = expit(B0 + B1 log a): a50 = e, a90 = 4.71
TRUE_A90 = float(np.exp((np.log(9.0) - B0) / B1))


def _trial(rng, n):
    sizes = rng.uniform(1.0, 8.0, n)
    hits = rng.random(n) < 1.0 / (1.0 + np.exp(-(B0 + B1 * np.log(sizes))))
    return sizes, hits


def test_a_known_curve_is_recovered():
    fit = fit_pod(*_trial(np.random.default_rng(3), 20000))
    assert fit.b0 == pytest.approx(B0, abs=0.15) and fit.b1 == pytest.approx(B1, abs=0.15)
    assert fit.a90 == pytest.approx(TRUE_A90, rel=0.02)
    assert fit.a90 < fit.a90_95 < 1.05 * fit.a90  # tight on so many flaws
    sizes = np.linspace(1.0, 8.0, 50)
    pod, low = fit.pod(sizes), fit.lower_bound(sizes)
    assert np.all(np.diff(pod) > 0) and np.all(low <= pod)
    assert float(fit.pod(fit.a90)) == pytest.approx(0.9)
    assert float(fit.lower_bound(fit.a90_95)) == pytest.approx(0.9, abs=1e-6)


def test_a90_95_covers_the_true_a90_in_about_95_percent_of_experiments():
    rng = np.random.default_rng(7)
    covered = [fit_pod(*_trial(rng, 120)).a90_95 >= TRUE_A90 for _ in range(300)]
    # Binomial standard error at 0.95 over 300 experiments: 0.013.
    assert 0.91 <= np.mean(covered) <= 0.99


def test_bad_hit_miss_data_is_refused_with_a_reason():
    with pytest.raises(ValueError, match="all 4 flaws are hits"):
        fit_pod([1, 2, 3, 4], [True] * 4)
    with pytest.raises(ValueError, match="separated by size"):
        fit_pod([1, 2, 3, 4], [False, False, True, True])
    with pytest.raises(ValueError, match="positive"):
        fit_pod([0, 2, 3, 4], [False, True, False, True])
    with pytest.raises(ValueError, match="3 sizes but 2"):
        fit_pod([1, 2, 3], [True, False])
    with pytest.raises(ValueError, match="at least three"):
        fit_pod([1, 2], [True, False])


def test_the_pod_figure_draws_the_fitted_curve_and_says_why_there_is_none():
    from epiray.report.pod_figure import pod_figure

    sizes, hits = _trial(np.random.default_rng(4), 400)
    separated = (np.array([1.0, 2.0, 3.0, 4.0]), np.array([False, False, True, True]))
    fig = pod_figure({"pores": (sizes, hits), "clusters": separated})
    fitted, none = fig.axes
    fit = fit_pod(sizes, hits)
    curve = next(line for line in fitted.get_lines() if line.get_label() == "POD (hit/miss fit)")
    x, y = curve.get_data()
    np.testing.assert_allclose(y, fit.pod(x))  # the curve drawn is the fitted one
    assert x.min() == sizes.min() and x.max() == sizes.max()
    assert fitted.get_title() == f"pores: {hits.sum()} of 400 found"
    assert any(f"a90 {fit.a90:.2f}" in t.get_text() for t in fitted.texts)
    assert not any(line.get_label() == "POD (hit/miss fit)" for line in none.get_lines())
    assert any("separated by size" in t.get_text().replace("\n", " ") for t in none.texts)
    with pytest.raises(ValueError, match="no group"):
        pod_figure({})
