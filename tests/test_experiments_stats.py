"""Paired statistics of the gym report against independent references (scipy, closed forms)."""

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
scipy_stats = pytest.importorskip("scipy.stats")

from experiments.stats import (  # noqa: E402
    bootstrap_paired,
    compare,
    paired_cells,
    paired_median_difference,
    paired_ratio,
    wilson_interval,
)


@pytest.mark.parametrize("k, n", [(0, 12), (3, 12), (7, 12), (12, 12), (1, 1), (40, 97)])
def test_wilson_interval_matches_scipy(k, n):
    ref = scipy_stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n, 0.95) == pytest.approx((ref.low, ref.high), abs=1e-12)


def test_wilson_interval_rejects_bad_input():
    with pytest.raises(ValueError, match="k must be an integer in"):
        wilson_interval(5, 4)
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        wilson_interval(0, 0)
    with pytest.raises(ValueError, match="confidence"):
        wilson_interval(1, 2, 1.0)


def test_one_cell_bootstrap_interval_matches_scipy_paired_bootstrap():
    rng = np.random.default_rng(3)
    base = rng.normal(100.0, 20.0, 40)
    ref = base + rng.normal(5.0, 10.0, 40)  # paired: correlated through base
    c = compare([ref], [base], n_boot=40_000, seed=1)
    res = scipy_stats.bootstrap(
        (ref, base),
        lambda r, b, axis=-1: r.mean(axis) - b.mean(axis),
        paired=True,
        vectorized=True,
        n_resamples=40_000,
        method="percentile",
        confidence_level=0.95,
        random_state=np.random.default_rng(2),
    )
    width = res.confidence_interval.high - res.confidence_interval.low
    assert c.difference == pytest.approx(np.mean(ref - base))
    assert c.difference_ci[0] == pytest.approx(res.confidence_interval.low, abs=0.05 * width)
    assert c.difference_ci[1] == pytest.approx(res.confidence_interval.high, abs=0.05 * width)
    # pairing matters: the unpaired interval of the same data is much wider
    unpaired = scipy_stats.bootstrap(
        (ref, base),
        lambda r, b, axis=-1: r.mean(axis) - b.mean(axis),
        paired=False,
        vectorized=True,
        n_resamples=10_000,
        method="percentile",
        random_state=np.random.default_rng(2),
    ).confidence_interval
    assert unpaired.high - unpaired.low > 1.5 * (c.difference_ci[1] - c.difference_ci[0])


def test_stratified_bootstrap_variance_equals_the_closed_form():
    # Resampling seeds within each cell: Var*(pooled difference) = sum_c (n_c / n)^2 s2_c / n_c with
    # s2_c the plug-in (ddof=0) variance of the cell's paired differences.
    rng = np.random.default_rng(0)
    sizes = [3, 5, 8, 4]
    ref = [rng.normal(10 * (c + 1), 3.0, n) for c, n in enumerate(sizes)]
    base = [r - rng.normal(1.0, 2.0 + c, r.size) for c, r in enumerate(ref)]
    n = sum(sizes)
    exact = sum((s / n) ** 2 * np.var(r - b) / s for s, r, b in zip(sizes, ref, base))
    boot = bootstrap_paired(ref, base, n_boot=100_000, seed=5)
    assert np.var(boot["difference"]) == pytest.approx(exact, rel=0.03)
    pooled = sum(s * np.mean(r - b) for s, r, b in zip(sizes, ref, base)) / n
    assert np.mean(boot["difference"]) == pytest.approx(pooled, abs=4 * np.sqrt(exact / 100_000))


def test_compare_point_statistics_by_hand_and_pairing_from_the_table():
    # Two cells, two seeds each; the ref wins cell (5, 10) only.
    rows = []
    for method, vals in {"LP-MPPI": [-49, -51, -31, -29], "MPPI": [-99, -101, -24, -26]}.items():
        for (h, n, seed), v in zip([(5, 10, 0), (5, 10, 1), (10, 10, 0), (10, 10, 1)], vals):
            rows.append(
                dict(
                    env="E",
                    method=method,
                    horizon=h,
                    num_samples=n,
                    seed=seed,
                    **{"return": float(v)},
                )
            )
    rows.append(
        dict(env="E", method="MPPI", horizon=5, num_samples=10, seed=7, **{"return": 0.0})
    )  # no partner
    cells, r, b, unpaired = paired_cells(pd.DataFrame(rows), "E", "LP-MPPI", "MPPI")
    assert cells == [(5, 10), (10, 10)] and unpaired == 1
    assert [list(x) for x in r] == [[-49, -51], [-31, -29]] and [list(x) for x in b] == [
        [-99, -101],
        [-24, -26],
    ]
    c = compare(r, b, n_boot=2000)
    assert c.cells_pct == pytest.approx((50.0 + -20.0) / 2)  # -50 vs -100: +50 %; -30 vs -25: -20 %
    assert c.ref_mean == pytest.approx(-40.0) and c.base_mean == pytest.approx(-62.5)
    assert c.pooled_pct == pytest.approx(100 * 22.5 / 62.5) and c.difference == pytest.approx(22.5)
    assert c.wins == 1 and c.cells == 2 and c.pairs == 4 and c.min_seeds == 2
    assert c.wins_wilson == pytest.approx(wilson_interval(1, 2))
    # the seeds barely matter here (+-1 around the cell means): every resample has the same winner
    assert c.wins_ci == (0.5, 0.5)
    assert c.difference_ci[0] <= c.difference <= c.difference_ci[1]


def test_compare_rejects_unpaired_cells():
    with pytest.raises(ValueError, match="same number"):
        compare([np.ones(3)], [np.ones(2)])
    with pytest.raises(ValueError, match="same number"):
        compare([np.ones(3)], [])


def test_paired_ratio_matches_scipy_paired_bootstrap_of_the_ratio_of_means():
    rng = np.random.default_rng(5)
    ref = rng.lognormal(np.log(0.35), 0.1, 10)  # e.g. LP-MPPI's MSSD over 10 seeds
    base = 9.0 * ref * rng.lognormal(0.0, 0.15, 10)  # paired: correlated through ref
    ratio, (lo, hi) = paired_ratio(ref, base, n_boot=40_000, seed=1)
    assert ratio == pytest.approx(base.mean() / ref.mean(), rel=1e-12)
    res = scipy_stats.bootstrap(
        (ref, base),
        lambda r, b, axis=-1: b.mean(axis) / r.mean(axis),
        paired=True,
        vectorized=True,
        n_resamples=40_000,
        method="percentile",
        confidence_level=0.95,
        random_state=np.random.default_rng(2),
    )
    width = res.confidence_interval.high - res.confidence_interval.low
    assert lo == pytest.approx(res.confidence_interval.low, abs=0.05 * width)
    assert hi == pytest.approx(res.confidence_interval.high, abs=0.05 * width)
    assert lo < ratio < hi


def test_paired_ratio_rejects_bad_input():
    with pytest.raises(ValueError, match="same number"):
        paired_ratio([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="same number"):
        paired_ratio([1.0], [1.0])
    with pytest.raises(ValueError, match="finite"):
        paired_ratio([1.0, np.nan], [1.0, 2.0])
    with pytest.raises(ValueError, match=r"mean\(ref\) must be > 0"):
        paired_ratio([0.0, 0.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="confidence"):
        paired_ratio([1.0, 2.0], [1.0, 2.0], confidence=0.0)


def test_paired_median_difference_matches_scipy_paired_bootstrap():
    rng = np.random.default_rng(7)
    start = rng.normal(0.0, 3.0, 15)  # a run's start state shifts both methods' distances alike
    ref = 120.0 + start + rng.normal(0.0, 1.0, 15)
    base = 118.5 + start + rng.normal(0.0, 1.0, 15)
    d, (lo, hi) = paired_median_difference(ref, base, n_boot=40_000, seed=1)
    assert d == pytest.approx(np.median(ref) - np.median(base), rel=1e-12)
    res = scipy_stats.bootstrap(
        (ref, base),
        lambda r, b, axis=-1: np.median(r, axis) - np.median(b, axis),
        paired=True,
        vectorized=True,
        n_resamples=40_000,
        method="percentile",
        confidence_level=0.95,
        random_state=np.random.default_rng(2),
    )
    width = res.confidence_interval.high - res.confidence_interval.low
    assert lo == pytest.approx(res.confidence_interval.low, abs=0.05 * width)
    assert hi == pytest.approx(res.confidence_interval.high, abs=0.05 * width)
    # a constant shift between paired runs: every resample gives that shift
    d, (lo, hi) = paired_median_difference(ref, ref - 2.5, n_boot=500)
    assert d == pytest.approx(2.5) and lo == pytest.approx(2.5) and hi == pytest.approx(2.5)


def test_paired_median_difference_rejects_bad_input():
    with pytest.raises(ValueError, match="same number"):
        paired_median_difference([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="finite"):
        paired_median_difference([1.0, np.inf], [1.0, 2.0])
    with pytest.raises(ValueError, match="confidence"):
        paired_median_difference([1.0, 2.0], [1.0, 2.0], confidence=1.0)
    with pytest.raises(ValueError, match="n_boot"):
        paired_median_difference([1.0, 2.0], [1.0, 2.0], n_boot=0)
