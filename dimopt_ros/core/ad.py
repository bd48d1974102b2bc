"""Exact derivatives with respect to the link lengths: dual numbers carried as complex.

Forward-mode differentiation propagates, with every quantity x, its derivative x' along
one direction of the design space: (x, x') (y, y') = (x y, x' y + x y'). A complex number
x + i h x' with a tiny step h does exactly that: the product is
x y - h^2 x' y' + i h (x' y + x y'), and with h = ``STEP`` = 2^-330 (about 5e-100) the
term h^2 x' y' (about 2e-199 x' y') lies far below the rounding of x y, so numpy's complex
arithmetic is dual arithmetic to the last bit that matters (sums, products and quotients
alike; the derivative is never a difference of two values, so there is no truncation or
cancellation error as in finite differences, and h, a power of two, scales exactly).
This is the complex-step derivative taken to its limit; it is exact for the operations
the kernel uses: + - * / on any values, and the square root of a positive value through
:func:`sqrt` (the dual rule). Clipping looks at the real part (:func:`clip`); angles are
taken from the real parts (:func:`primal`) and need no derivatives.

Why complex and not a class of duals: one numpy call on complex arrays does the value
and the derivative together, where a dual class needs three or four calls and a Python
method per operation; with the gradient an evaluation takes about 2.4 times one
without, instead of 6 (bench/bench_core.py).

The three directions (d/da1, d/da2, d/da3) are three copies of the batch: for D designs
the kernel runs on 3 D complex "designs", row j D + i being design i with a_(j+1)
perturbed by i h (:func:`seed`). Every array of the kernel is then (3 D, N) or (3 D, 1) or
a path constant (N,), one numpy call serves the value and all three derivatives, and the
same kinematics and dynamics code runs on float arrays (values only) or on complex ones.
"""
from __future__ import annotations

from typing import Any, Sequence, cast

import numpy as np
from numpy.typing import NDArray

DIRECTIONS = 3     # the link lengths a1, a2, a3
STEP = 2.0 ** -330  # the imaginary step h (about 4.6e-100; a power of 2: exact scaling)

# a quantity of the kernel: a real array (values only) or a complex one (values and
# derivatives, see seed), (3 D, N), (3 D, 1), (D, N) or a path constant (N,)
Batch = NDArray[Any]


def seed(links: NDArray[np.float64]) -> tuple[Batch, Batch, Batch]:
    """Complex columns ``(a1, a2, a3)``, each (3 D, 1), of D designs ``links`` (D, 3):
    copy j carries the derivative direction d/da_(j+1)."""
    D = links.shape[0]
    cols = np.tile(links, (DIRECTIONS, 1)).astype(complex)
    for j in range(DIRECTIONS):
        cols[j * D:(j + 1) * D, j] += 1j * STEP
    return cast('tuple[Batch, Batch, Batch]', tuple(cols[:, j:j + 1] for j in range(DIRECTIONS)))


def primal(x: Batch) -> Batch:
    """The values: ``x`` itself if real, else the real part of its first copy (the first
    third of the rows of a batch array; a path constant (N,) has no copies)."""
    if not np.iscomplexobj(x):
        return x
    x = np.asarray(x)
    if x.ndim < 2:
        return x.real
    return x.real[:x.shape[0] // DIRECTIONS]


def jacobian(comps: Sequence[Batch], D: int, N: int) -> NDArray[np.float64]:
    """The derivatives of batch quantities ``comps`` (K of them, each (3 D, N) or
    broadcasting to it) as a (D, N, K, 3) array: [i, n, k, j] = d comps[k][i, n] / d
    a_(j+1); a real component (a path constant) does not depend on the links: zeros."""
    out = np.zeros((len(comps), DIRECTIONS, D, N))
    for k, x in enumerate(comps):
        if np.iscomplexobj(x):
            im = np.broadcast_to(x, (DIRECTIONS * D, N)).imag.reshape(DIRECTIONS, D, N)
            np.multiply(im, 1.0 / STEP, out=out[k])
    return np.ascontiguousarray(out.transpose(2, 3, 0, 1))


def sqrt(x: Batch, sign: float = 1.0) -> Batch:
    """``sign * sqrt(x)`` for x > 0; on a dual, by the dual rule (sqrt x)' = x' / (2 sqrt x)
    (numpy's complex square root is exact too, but several times slower)."""
    if not np.iscomplexobj(x):
        return np.sqrt(x) if sign > 0 else -np.sqrt(x)
    root = np.sqrt(x.real)
    out = np.empty_like(x)
    out.real = sign * root
    out.imag = x.imag * (0.5 * sign / root)
    return out


def clip(x: Batch, lo: float, hi: float) -> Batch:
    """``x`` with its value clipped to [lo, hi] IN PLACE (derivatives kept); ``x`` must be
    a fresh array."""
    part = x.real          # a view (x itself for a real array)
    np.clip(part, lo, hi, out=part)
    return x
