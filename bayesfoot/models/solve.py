"""Sparse, unrolled LDLᵀ solve of small complex-symmetric systems, batched elementwise.

The dynamic stiffness D(ω) = K − ω²M + iωC of a lumped model is complex
symmetric and small (7×7 for fas8) but is needed for thousands of
(subject, frequency) pairs. Instead of a batched dense LAPACK call, each matrix
entry is an array over the batch (frequencies as the fast axis) and the
elimination is unrolled in Python over the *structural* non-zeros only, so XLA
fuses it into a few vector loops and structural zeros cost nothing.

No pivoting: −i·D = ωC − i(K − ω²M) has a positive semi-definite real part when
damping is non-negative, a class for which Gaussian elimination without
pivoting is stable (Higham, *Accuracy and Stability of Numerical Algorithms*,
2nd ed., §10.4, complex symmetric matrices with positive definite real part).
The tests compare against LAPACK's pivoted solve over wide random parameters.

Derivatives use a custom JVP, dx = D⁻¹(db − dD·x), reusing the factors; JAX
transposes it for reverse mode (one adjoint solve), so gradients cost about
one extra solve instead of differentiating through the elimination.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import numpy as np

Key = tuple[int, int]


def min_degree_order(pattern: np.ndarray) -> tuple[int, ...]:
    """Greedy minimum-degree elimination order for a symmetric sparsity pattern."""
    n = pattern.shape[0]
    adj = {i: {k for k in range(n) if k != i and pattern[i, k]} for i in range(n)}
    order: list[int] = []
    remaining = set(range(n))
    while remaining:
        j = min(remaining, key=lambda i: (len(adj[i] & remaining), i))
        nbrs = adj[j] & remaining
        for a in nbrs:
            adj[a] |= nbrs - {a}
        order.append(j)
        remaining.remove(j)
    return tuple(order)


def _sub(acc, term):
    return -term if acc is None else acc - term


def _factor(a: dict[Key, jax.Array], n: int):
    """In-place style LDLᵀ over structural entries (upper triangle, permuted indices)."""
    a = dict(a)
    lower: dict[Key, jax.Array] = {}
    pivots = []
    for j in range(n):
        inv = 1.0 / a[(j, j)]
        pivots.append(a[(j, j)])
        rows = [i for i in range(j + 1, n) if (j, i) in a]
        for i in rows:
            lower[(i, j)] = a[(j, i)] * inv
        for i in rows:
            for k in rows:
                if k >= i:
                    a[(i, k)] = _sub(a.get((i, k)), lower[(i, j)] * a[(j, k)])
    return lower, pivots


def _solve_factored(lower, pivots, b: Sequence, n: int) -> list:
    y = list(b)
    for j in range(n):
        if y[j] is None:
            continue
        for i in range(j + 1, n):
            if (i, j) in lower:
                y[i] = _sub(y[i], lower[(i, j)] * y[j])
    x: list = [None] * n
    for j in reversed(range(n)):
        acc = None if y[j] is None else y[j] / pivots[j]
        for i in range(j + 1, n):
            if (i, j) in lower and x[i] is not None:
                acc = _sub(acc, lower[(i, j)] * x[i])
        x[j] = acc
    return x


def make_symmetric_solver(pattern: np.ndarray) -> tuple[tuple[Key, ...], Callable]:
    """Build ``solve(entries, b) -> x`` for complex-symmetric systems with this pattern.

    Returns the tuple of upper-triangle keys (i ≤ k, original indices) whose
    values ``entries`` must hold, in that order, and the solver. ``b`` and the
    returned ``x`` are tuples of n arrays (broadcast-compatible batch shapes).
    """
    pattern = np.asarray(pattern, dtype=bool)
    n = pattern.shape[0]
    if not np.array_equal(pattern, pattern.T) or not pattern.diagonal().all():
        raise ValueError("pattern must be symmetric with a full diagonal")
    keys = tuple((i, k) for i in range(n) for k in range(i, n) if pattern[i, k])
    order = min_degree_order(pattern)
    pos = {old: new for new, old in enumerate(order)}

    def to_permuted(entries) -> dict[Key, jax.Array]:
        out = {}
        for (i, k), v in zip(keys, entries):
            pi, pk = sorted((pos[i], pos[k]))
            out[(pi, pk)] = v
        return out

    def solve_permuted(lower, pivots, b):
        bp = [b[old] for old in order]
        xp = _solve_factored(lower, pivots, bp, n)
        x = [None] * n
        for new, old in enumerate(order):
            x[old] = xp[new]
        return x

    @jax.custom_jvp
    def solve(entries, b):
        lower, pivots = _factor(to_permuted(entries), n)
        return tuple(solve_permuted(lower, pivots, b))

    @solve.defjvp
    def solve_jvp(primals, tangents):
        entries, b = primals
        d_entries, d_b = tangents
        lower, pivots = _factor(to_permuted(entries), n)
        x = solve_permuted(lower, pivots, b)
        # residual r = db − dD·x, with dD symmetric from its upper-triangle entries
        r = list(d_b)
        for (i, k), dv in zip(keys, d_entries):
            r[i] = r[i] - dv * x[k]
            if i != k:
                r[k] = r[k] - dv * x[i]
        dx = solve_permuted(lower, pivots, r)
        return tuple(x), tuple(dx)

    return keys, solve
