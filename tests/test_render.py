"""Heatmap colour scale: one outlier cell must not wash out the others."""

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from experiments.render import percent_norm  # noqa: E402


def test_outlier_does_not_make_large_improvements_look_neutral():
    cells = np.array([[3317.0, 92.9], [183.8, 91.9]])  # docs/results/gym-ant, LP-MPPI vs SMPPI
    norm = percent_norm(cells)
    assert norm(0.0) == pytest.approx(0.5)  # 0 % is the neutral middle
    assert norm(-3317.0) == pytest.approx(0.0) and norm(3317.0) == pytest.approx(1.0)
    assert norm(92.9) > 0.75 and norm(183.8) > norm(92.9) and norm(-92.9) < 0.25
    # the closed form: t(x) = sign(x) 10 (c + log10(|x| / 10)) beyond +-10 %, t(x) = c x within,
    # c = 1 / (1 - 1/10); the colour is (t(x) - t(-max)) / (t(max) - t(-max)). (A linear scale over
    # the whole range puts +92.9 % at 0.514, next to neutral.)
    c = 1.0 / (1.0 - 0.1)

    def t(x):
        return np.sign(x) * 10.0 * (c + np.log10(abs(x) / 10.0)) if abs(x) > 10.0 else c * x

    for x in (92.9, 183.8, -92.9, 7.5, -3.0, 10.0, 1000.0):
        assert norm(x) == pytest.approx(
            (t(x) - t(-3317.0)) / (t(3317.0) - t(-3317.0)), rel=1e-12
        ), x
    # within +-10 % the scale is linear
    assert norm(5.0) - 0.5 == pytest.approx(0.5 - norm(-5.0)) and norm(10.0) - norm(
        5.0
    ) == pytest.approx(norm(5.0) - 0.5)


def test_small_values_keep_a_readable_range():
    norm = percent_norm(np.array([[1.0, -2.0], [np.nan, 0.5]]))
    assert norm.vmax == 20.0 and norm.vmin == -20.0
