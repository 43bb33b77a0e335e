"""The TorchScript assignment solver against SciPy (segtrack/deploy/assignment.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.optimize import linear_sum_assignment

from segtrack.deploy.assignment import gated_assignment, pairwise_sum, solve_assignment
from segtrack.tracking.matching import linear_assignment


@pytest.fixture(scope="module")
def scripted():
    return torch.jit.script(solve_assignment), torch.jit.script(gated_assignment)


def _random_matrix(rng: np.random.Generator, kind: int) -> np.ndarray:
    rows, cols = int(rng.integers(1, 13)), int(rng.integers(1, 13))
    if kind == 0:  # small integers: many exact ties
        return rng.integers(0, 4, (rows, cols)).astype(np.float64)
    if kind == 1:
        return rng.random((rows, cols))
    if kind == 2:  # one decimal: ties only up to rounding, which the solver must reproduce
        return np.round(rng.random((rows, cols)) * 10) / 10 + 0.1
    if kind == 3:  # forbidden pairs, as gating makes them
        m = rng.random((rows, cols))
        m[rng.random((rows, cols)) < 0.3] = np.inf
        return m
    if kind == 4:  # negative and large entries
        return rng.normal(0.0, 1.0, (rows, cols)) * 10.0 ** rng.integers(-3, 12)
    m = rng.random((rows, cols))  # the tracker's constant in place of gated pairs
    m[rng.random((rows, cols)) < 0.5] = 2.0 * (m.sum() + 2.0)
    return m


def test_same_matching_as_scipy_on_random_rectangular_matrices(scripted) -> None:
    solve, _ = scripted
    rng = np.random.default_rng(0)
    compared = infeasible = 0
    for trial in range(1800):
        m = _random_matrix(rng, trial % 6)
        try:
            ref = linear_sum_assignment(m)
        except ValueError:
            with pytest.raises(Exception, match="infeasible"):
                solve(torch.from_numpy(m))
            infeasible += 1
            continue
        rows, cols = solve(torch.from_numpy(m))
        assert rows.dtype == torch.int64 and cols.dtype == torch.int64
        np.testing.assert_array_equal(rows.numpy(), ref[0], err_msg=f"trial {trial}\n{m}")
        np.testing.assert_array_equal(cols.numpy(), ref[1], err_msg=f"trial {trial}\n{m}")
        compared += 1
    assert compared > 1500 and infeasible > 0  # both paths were exercised


def test_eager_and_scripted_agree_and_float32_input(scripted) -> None:
    solve, _ = scripted
    m = np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0], [1.0, 1.0, 1.0]])
    ref = linear_sum_assignment(m)
    for fn in (solve, solve_assignment):
        rows, cols = fn(torch.from_numpy(m).float())
        assert rows.tolist() == ref[0].tolist() and cols.tolist() == ref[1].tolist()


@pytest.mark.parametrize("shape", [(0, 5), (5, 0), (0, 0)])
def test_empty_matrices(scripted, shape) -> None:
    solve, gated = scripted
    for fn in (solve, solve_assignment):
        rows, cols = fn(torch.zeros(shape, dtype=torch.float64))
        assert rows.shape == (0,) and cols.shape == (0,) and rows.dtype == torch.int64
    rows, cols = gated(torch.zeros(shape, dtype=torch.float64), 1.0)
    assert rows.numel() == 0 and cols.numel() == 0


def test_invalid_entries_are_refused(scripted) -> None:
    solve, _ = scripted
    for bad in (np.nan, -np.inf):
        m = np.array([[1.0, bad], [0.5, 2.0]])
        with pytest.raises(ValueError, match="invalid"):
            linear_sum_assignment(m)
        with pytest.raises(Exception, match="NaN or -inf"):
            solve(torch.from_numpy(m))
    with pytest.raises(Exception, match="matrix"):
        solve(torch.zeros(3))


def test_gated_assignment_is_the_numpy_trackers_linear_assignment(scripted) -> None:
    _, gated = scripted
    rng = np.random.default_rng(1)
    nonempty = 0
    for trial in range(1200):
        rows, cols = int(rng.integers(1, 16)), int(rng.integers(1, 16))
        m = rng.random((rows, cols)) * 1.3
        m[rng.random((rows, cols)) < 0.3] = np.inf
        if trial % 3 == 0:
            m = np.round(m * 5) / 5
        matches, _, _ = linear_assignment(m, 1.0)
        r, c = gated(torch.from_numpy(m), 1.0)
        assert list(zip(r.tolist(), c.tolist())) == [tuple(p) for p in matches], f"trial {trial}\n{m}"
        nonempty += bool(matches)
    assert nonempty > 1000
    r, c = gated(torch.full((3, 4), np.inf, dtype=torch.float64), 1.0)
    assert r.numel() == 0 and c.numel() == 0


def test_pairwise_sum_is_numpys_sum() -> None:
    scripted_sum = torch.jit.script(pairwise_sum)
    rng = np.random.default_rng(2)
    for n in list(range(0, 40)) + [127, 128, 129, 255, 256, 257, 1000, 4099]:
        x = rng.random(n) * 10.0 ** rng.integers(-3, 4, n)
        assert pairwise_sum(x.tolist()) == x.sum()
        assert scripted_sum(x.tolist()) == x.sum()
    # Sequential summation differs from NumPy's on some of these, so the test can tell.
    x = rng.random(1000)
    assert any(sum(y.tolist()) != y.sum() for y in (x, x * 3.3, x[:517], x[:130]))
