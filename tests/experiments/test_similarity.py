"""DTW distance and the success test of Table IV."""
import numpy as np
import pytest

from torchmanifold.experiments.similarity import dtw, nearest_demo_dtw, success


def naive_dtw(a, b):
    """The symmetric-weight recurrence, cell by cell."""
    t, n = len(a), len(b)
    acc = np.full((t + 1, n + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, t + 1):
        for j in range(1, n + 1):
            c = np.linalg.norm(a[i - 1] - b[j - 1])
            acc[i, j] = min(acc[i - 1, j] + c, acc[i, j - 1] + c, acc[i - 1, j - 1] + 2 * c)
    return acc[t, n] / (t + n)


def test_matches_the_naive_recurrence():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(3, 7, 2)), rng.normal(size=(3, 5, 2))
    want = [naive_dtw(x, y) for x, y in zip(a, b)]
    assert np.allclose(dtw(a, b, resample=None), want)


def test_parallel_offset_is_its_distance():
    s = np.linspace(0, 1, 30)
    a = np.stack([s, 0 * s], -1)[None]
    b = np.stack([s, 0 * s + 0.1], -1)
    assert dtw(a, b)[0] == pytest.approx(0.1, rel=1e-6)
    assert dtw(a, a[0])[0] == pytest.approx(0.0, abs=1e-12)
    # speed along the curve does not matter (arc-length resampling)
    assert dtw(np.stack([s ** 3, 0 * s], -1)[None], a[0])[0] == pytest.approx(0.0, abs=1e-9)


def test_success_needs_both_end_and_shape():
    s = np.linspace(0, 1, 50)
    demo = np.stack([s, np.sin(np.pi * s) * 0.2], -1)
    good = demo + [0.0, 0.01]
    good[-1] = demo[-1]
    short = demo[:40]                                   # stops early
    across = np.stack([s, 0 * s], -1)                   # ends right, wrong shape
    test = success(np.stack([good, short[np.r_[:40, [39] * 10]], across]), demo[-1],
                   demo[None], extent=1.0)
    assert test["success"].tolist() == [True, False, False]
    assert test["dtw"][2] > 0.05 and test["end_error"][1] > 0.01
    assert nearest_demo_dtw(np.stack([good]), np.stack([across, demo]))[0] < 0.02
    nan = good.copy()
    nan[5] = np.nan
    assert not success(nan[None], demo[-1], demo[None], 1.0)["success"][0]


def test_bad_shapes():
    with pytest.raises(ValueError, match="a: expected shape"):
        dtw(np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="b: expected shape"):
        dtw(np.zeros((2, 3, 2)), np.zeros((3, 3, 3)))
