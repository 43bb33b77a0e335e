"""Exact linear assignment in TorchScript: the shortest augmenting path method (Jonker-Volgenant
style, as Crouse describes it for rectangular problems), float64, no SciPy.

:func:`solve_assignment` returns what ``scipy.optimize.linear_sum_assignment`` returns: row and
column indices ``int64 [K]`` (``K = min(R, C)``) of a minimum-cost matching, rows ascending. It
follows the same sequence of floating-point operations and the same tie rules as SciPy's
solver (rows augmented in order; columns scanned from the last one down; among columns with
equally short paths the last unassigned one wins, else the first; a tall matrix is solved
transposed), so it gives the same matching as SciPy, ties included, on every matrix we compared
(see ``tests/test_deploy_assignment.py``). Where several matchings have the minimum cost, the
one chosen is therefore SciPy's, not an arbitrary one.

:func:`gated_assignment` is the tracker's use of it (``segtrack.tracking.matching.
linear_assignment`` in tensors): entries that are not finite or above ``max_cost`` are
inadmissible, are replaced by a constant larger than any sum of admissible costs (computed with
NumPy's pairwise summation, so the very number the NumPy tracker uses) and are dropped from the
result.

Everything here is plain TorchScript (lists of Python floats, which are IEEE doubles), so the
functions run eagerly and compile with ``torch.jit.script``.
"""

from __future__ import annotations

import math
from typing import List, Tuple

import torch
from torch import Tensor

def _augmenting_path(
    cost: List[float],
    n_cols: int,
    u: List[float],
    v: List[float],
    path: List[int],
    row4col: List[int],
    shortest: List[float],
    start_row: int,
    seen_rows: List[bool],
    seen_cols: List[bool],
) -> Tuple[int, float]:
    """Dijkstra-like search for the shortest augmenting path from ``start_row`` over reduced
    costs ``cost - u - v``; returns ``(sink column, path length)`` or ``(-1, inf)`` when no
    column can be reached (an infeasible matrix). Fills ``path``, ``shortest`` and the ``seen``
    flags for the dual update."""
    for k in range(len(seen_rows)):
        seen_rows[k] = False
    for k in range(n_cols):
        seen_cols[k] = False
        shortest[k] = math.inf
    # Columns still to scan, last column first: on a constant matrix this gives the identity.
    remaining: List[int] = [n_cols - 1 - k for k in range(n_cols)]
    min_val = 0.0
    row = start_row
    sink = -1
    while sink == -1:
        seen_rows[row] = True
        best = -1
        lowest = math.inf
        base = row * n_cols
        for pos in range(len(remaining)):
            col = remaining[pos]
            reduced = min_val + cost[base + col] - u[row] - v[col]
            if reduced < shortest[col]:
                path[col] = row
                shortest[col] = reduced
            # Equal lengths: prefer a free column (it ends the search).
            if shortest[col] < lowest or (shortest[col] == lowest and row4col[col] == -1):
                lowest = shortest[col]
                best = pos
        min_val = lowest
        if min_val == math.inf:
            return -1, math.inf
        col = remaining[best]
        if row4col[col] == -1:
            sink = col
        else:
            row = row4col[col]
        seen_cols[col] = True
        remaining[best] = remaining[len(remaining) - 1]
        remaining.pop()
    return sink, min_val


def _solve_wide(cost: List[float], n_rows: int, n_cols: int) -> List[int]:
    """Column of each row (``n_rows <= n_cols``) of a minimum-cost matching of the row-major
    ``cost``, which must be non-negative and free of NaN and -inf."""
    u: List[float] = [0.0] * n_rows
    v: List[float] = [0.0] * n_cols
    shortest: List[float] = [0.0] * n_cols
    path: List[int] = [-1] * n_cols
    col4row: List[int] = [-1] * n_rows
    row4col: List[int] = [-1] * n_cols
    seen_rows: List[bool] = [False] * n_rows
    seen_cols: List[bool] = [False] * n_cols
    for cur in range(n_rows):
        sink, min_val = _augmenting_path(cost, n_cols, u, v, path, row4col, shortest, cur, seen_rows, seen_cols)
        if sink < 0:
            raise ValueError("solve_assignment: cost matrix is infeasible (some row can reach no finite column)")
        u[cur] += min_val
        for i in range(n_rows):
            if seen_rows[i] and i != cur:
                u[i] += min_val - shortest[col4row[i]]
        for j in range(n_cols):
            if seen_cols[j]:
                v[j] -= min_val - shortest[j]
        # Flip the path's edges: every row on it takes the column it was reached through.
        col = sink
        while True:
            i = path[col]
            row4col[col] = i
            previous = col4row[i]
            col4row[i] = col
            col = previous
            if i == cur:
                break
    return col4row


def _check_cost(cost: Tensor, name: str) -> None:
    if cost.dim() != 2:
        raise ValueError("{}: cost must be a [rows, cols] matrix, got {} dimensions".format(name, cost.dim()))


def _as_list(cost: Tensor) -> List[float]:
    """Row-major float64 entries of a ``[R, C]`` matrix as Python floats."""
    return cost.to(device=torch.device("cpu"), dtype=torch.float64).contiguous().reshape(-1).tolist()


def assignment_lists(flat: List[float], n_rows: int, n_cols: int) -> Tuple[List[int], List[int]]:
    """:func:`solve_assignment` on a row-major ``n_rows x n_cols`` matrix given as a list of
    floats; returns the rows (ascending) and columns as lists. The tracker calls this form: a
    handful of list operations instead of a dozen tensor operations per matrix."""
    if n_rows == 0 or n_cols == 0:
        return [], []
    for x in flat:
        if math.isnan(x) or x == -math.inf:
            raise ValueError("solve_assignment: cost matrix contains NaN or -inf entries")
    if n_cols >= n_rows:
        return [r for r in range(n_rows)], _solve_wide(flat, n_rows, n_cols)
    # A tall matrix is solved transposed ([C, R]): row i there is column i of the caller's.
    transposed: List[float] = []
    for c in range(n_cols):
        for r in range(n_rows):
            transposed.append(flat[r * n_cols + c])
    row_of_col = _solve_wide(transposed, n_cols, n_rows)
    col_of_row: List[int] = [-1] * n_rows
    for c in range(n_cols):
        col_of_row[row_of_col[c]] = c
    rows: List[int] = []
    cols: List[int] = []
    for r in range(n_rows):
        if col_of_row[r] >= 0:
            rows.append(r)
            cols.append(col_of_row[r])
    return rows, cols


def solve_assignment(cost: Tensor) -> Tuple[Tensor, Tensor]:
    """Minimum-cost matching of a ``[R, C]`` cost matrix (any real dtype, solved in float64).

    Returns ``(rows, cols)``, ``int64 [min(R, C)]``, rows ascending, as
    ``scipy.optimize.linear_sum_assignment``; ``R = 0`` or ``C = 0`` gives two empty tensors.
    ``+inf`` entries are forbidden pairs; a matrix with NaN or ``-inf`` entries, or one where
    some row cannot be matched to a finite entry, raises ``ValueError``. Ties are broken
    exactly as SciPy breaks them (see the module docstring).
    """
    _check_cost(cost, "solve_assignment")
    # Entries are used as given (no shift to a non-negative matrix): SciPy 1.17 does not shift
    # either, and a shift would round the costs differently and so break ties differently.
    rows, cols = assignment_lists(_as_list(cost), int(cost.shape[0]), int(cost.shape[1]))
    return torch.tensor(rows, dtype=torch.int64), torch.tensor(cols, dtype=torch.int64)


def _block_sum(x: List[float], start: int, n: int) -> float:
    """NumPy's pairwise summation of ``x[start:start + n]`` for ``n <= 128``: one sequential
    sum below 8 terms, else eight interleaved partial sums added as a tree."""
    if n < 8:
        total = -0.0
        for k in range(start, start + n):
            total += x[k]
        return total
    r: List[float] = [x[start + k] for k in range(8)]
    end = start + n - n % 8
    k = start + 8
    while k < end:
        for lane in range(8):
            r[lane] += x[k + lane]
        k += 8
    total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while k < start + n:
        total += x[k]
        k += 1
    return total


def pairwise_sum(x: List[float]) -> float:
    """``numpy.sum`` of a contiguous float64 vector, bit for bit: ``0.0`` plus NumPy's pairwise
    sum, whose halves above 128 terms split at a multiple of 8 (written without recursion,
    which TorchScript lacks)."""
    n = len(x)
    if n <= 128:
        return 0.0 + _block_sum(x, 0, n)
    tasks: List[Tuple[int, int, bool]] = [(0, n, False)]
    values: List[float] = []
    while len(tasks) > 0:
        start, m, combine = tasks.pop()
        if combine:
            right = values.pop()
            left = values.pop()
            values.append(left + right)
        elif m <= 128:
            values.append(_block_sum(x, start, m))
        else:
            half = m // 2
            half -= half % 8
            tasks.append((start, m, True))
            tasks.append((start + half, m - half, False))
            tasks.append((start, half, False))
    return 0.0 + values[0]


def gated_assignment_lists(flat: List[float], n_rows: int, n_cols: int, max_cost: float) -> Tuple[List[int], List[int]]:
    """:func:`gated_assignment` on a row-major matrix given as a list of floats; returns the
    admissible pairs' rows (ascending) and columns as lists."""
    if n_rows == 0 or n_cols == 0:
        return [], []
    admissible: List[bool] = [not math.isnan(x) and not math.isinf(x) and x <= max_cost for x in flat]
    finite: List[float] = []
    for k in range(len(flat)):
        if admissible[k]:
            finite.append(abs(flat[k]))
    if len(finite) == 0:
        return [], []
    big = (pairwise_sum(finite) + abs(max_cost) + 1.0) * 2.0
    filled: List[float] = [flat[k] if admissible[k] else big for k in range(len(flat))]
    rows, cols = assignment_lists(filled, n_rows, n_cols)
    kept_rows: List[int] = []
    kept_cols: List[int] = []
    for r, c in zip(rows, cols):
        if admissible[r * n_cols + c]:
            kept_rows.append(r)
            kept_cols.append(c)
    return kept_rows, kept_cols


def gated_assignment(cost: Tensor, max_cost: float) -> Tuple[Tensor, Tensor]:
    """Admissible pairs ``(rows, cols)`` (``int64 [K]``, rows ascending) of the matching the
    NumPy tracker's ``linear_assignment(cost, max_cost)`` makes: among matchings, the most
    admissible pairs (finite and ``<= max_cost``), then the lowest total cost."""
    _check_cost(cost, "gated_assignment")
    rows, cols = gated_assignment_lists(_as_list(cost), int(cost.shape[0]), int(cost.shape[1]), max_cost)
    return torch.tensor(rows, dtype=torch.int64), torch.tensor(cols, dtype=torch.int64)
