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
    # linear over the whole range (the old scale) put +92.9 % at 0.514, next to neutral
    assert 0.5 + 0.5 * 92.9 / 3317.0 < 0.52
    assert norm(92.9) > 0.75 and norm(183.8) > norm(92.9) and norm(-92.9) < 0.25
    # within +-10 % the scale is linear
    assert norm(5.0) - 0.5 == pytest.approx(0.5 - norm(-5.0)) and norm(10.0) - norm(5.0) == pytest.approx(norm(5.0) - 0.5)


def test_small_values_keep_a_readable_range():
    norm = percent_norm(np.array([[1.0, -2.0], [np.nan, 0.5]]))
    assert norm.vmax == 20.0 and norm.vmin == -20.0
