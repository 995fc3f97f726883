import numpy as np
import pytest

from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import invert_transform
from handeye_cli.vision import opencv_methods

from ..conftest import random_transform


@pytest.mark.parametrize("method", opencv_methods.METHODS)
def test_every_method_is_exact_on_noise_free_data(rng, method):
    # The wrapper must hand each OpenCV function the frames it expects: a wrong
    # direction anywhere would show up as a gross error here.
    x = random_transform(rng)
    target2world = random_transform(rng)
    hand2world = np.array([random_transform(rng, 0.6, 0.3) for _ in range(8)])
    target2cam = np.array([invert_transform(h @ x) @ target2world for h in hand2world])
    assert np.abs(opencv_methods.solve(method, hand2world, target2cam) - x).max() < 1e-8


def test_unknown_method():
    with pytest.raises(UsageError, match="unknown method 'magic'"):
        opencv_methods.solve("magic", np.zeros((3, 4, 4)), np.zeros((3, 4, 4)))
