"""The 3-D static fit's joint curl test and K's intervals over seeded repeats (calibration_3d.py; the
benchmark bench_curl_3d.py tables size, power and coverage at 2000 fits per case).

Under the hardest condition of real subjects (10:1 anisotropic force noise and a 10 % trial-to-trial
stiffness CV), 16 epochs along the cube's diagonals, a symmetric subject: the 5 % test's size within the
binomial range of 120 repeats, and the 95 % intervals of the nine entries covering 93-97 % (intervals 1.3
times too narrow or too wide cover about 0.87 or 0.99).
"""

import numpy as np
import pytest

from . import calibration_3d as cal

pytestmark = pytest.mark.xdist_group("curl_3d")


@pytest.fixture(scope="module")
def null():
    return cal.run("cv 0.1, anisotropic", 16, 120)


def test_the_joint_curl_test_has_its_size_in_space(null):
    assert null.p.shape == (120,) and np.all((0 <= null.p) & (null.p <= 1))
    assert 0.015 <= null.size() <= 0.10, null.size()


def test_the_intervals_of_k_cover_95_percent_in_space(null):
    assert null.cover.shape == (120, 3, 3)
    assert 0.93 <= null.cover.mean() <= 0.97, null.cover.mean()
    assert np.all(null.cover.mean(axis=0) >= 0.88), null.cover.mean(axis=0)  # no entry far off


def test_a_curl_is_found_in_space():
    """A curl of ||Ka||/||Ks|| = 0.1 along (1, 2, 3) is rejected in at least 18 of 20 repeats."""
    out = cal.run("cv 0.1, anisotropic", 16, 20, seed0=5_000_000, K=cal.with_curl(0.1))
    assert out.size() >= 0.9, out.size()
