"""core/numeric: numpy's median and set operations, the same numbers bit for bit, without numpy.ma."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

from handeye_cli.core.numeric import complement, distinct_sorted, index_mask, median


@pytest.mark.parametrize("seed", range(4))
def test_median_is_numpys_bit_for_bit_with_ties_nans_and_axes(seed):
    rng = np.random.default_rng(seed)
    for _ in range(300):
        shape = tuple(int(v) for v in rng.integers(1, 7, size=rng.integers(1, 4)))
        a = rng.normal(size=shape) * 10.0 ** rng.integers(-6, 6)
        if rng.random() < 0.3:
            a = np.round(a, 1)  # ties
        if rng.random() < 0.2:
            a.flat[rng.integers(a.size)] = np.nan
        for axis in (None, *range(a.ndim)):
            ours, theirs = median(a, axis=axis), np.median(a, axis=axis)
            assert type(ours) is type(theirs)
            assert np.asarray(ours).dtype == np.asarray(theirs).dtype and np.shape(ours) == np.shape(theirs)
            assert np.array_equal(ours, theirs, equal_nan=True)


def test_median_of_integers_and_of_nothing_as_numpy():
    assert median(np.arange(6)) == np.median(np.arange(6)) == 2.5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        assert np.isnan(median(np.zeros(0))) and np.isnan(np.median(np.zeros(0)))


def test_distinct_sorted_complement_and_index_mask_are_numpys_unique_setdiff1d_and_isin():
    rng = np.random.default_rng(7)
    for _ in range(200):
        values = rng.integers(-5, 20, size=rng.integers(0, 30))
        assert np.array_equal(distinct_sorted(values), np.unique(values))
        n = int(rng.integers(1, 30))
        held = rng.choice(n, size=int(rng.integers(0, n + 1)), replace=False)
        ours, theirs = complement(n, held), np.setdiff1d(np.arange(n), held)
        assert np.array_equal(ours, theirs) and ours.dtype == theirs.dtype
        images = rng.integers(0, n, size=int(rng.integers(0, 40)))  # e.g. the image of each corner
        assert np.array_equal(index_mask(n, held)[images], np.isin(images, held))
        assert np.array_equal(index_mask(n, held), np.isin(np.arange(n), held))


def test_they_do_not_load_numpy_ma():
    probe = ("import sys\nimport numpy as np\n"
             "from handeye_cli.core.numeric import complement, distinct_sorted, median\n"
             "median(np.arange(7.0)); median(np.ones((3, 4)), axis=1); distinct_sorted([3, 1, 3]); complement(5, [1])\n"
             "print('numpy.ma' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "False"
