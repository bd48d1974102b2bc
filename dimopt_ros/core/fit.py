"""Velocities and accelerations of a path given only as stamped positions (another
planner's poses), by local quadratic least squares that is exact on every phase of
constant acceleration.

Each window of :data:`WINDOW` consecutive samples gets a quadratic fit per coordinate.
A sample takes its rates from the window around it that fits best (essentially
non-oscillatory selection): inside a phase of constant acceleration every window that
stays in the phase fits exactly, so the rates there are exact, and near an acceleration
jump the windows that straddle it fit badly and are not chosen. A sample where the fit
from the left and the fit from the right are both exact but their accelerations differ
is a knot of the profile: it becomes two rows (the left and the right acceleration), as
our own paths carry their knots. Raw finite differences instead smear each jump over
the neighbouring intervals (1.4 % off U at 101 poses of a triangular profile).
Noisy positions are smoothed by the same fits (no knot is found then).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidParameterError

WINDOW = 5                  # samples per local fit
EXACT = 1e-9                # rms residual / position scale below which a fit is exact


def _fits(t: NDArray[np.float64], p: NDArray[np.float64], w: int
          ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Quadratic least-squares fits of every window of ``w`` samples: centres (m,),
    coefficients (m, 3, 3) [c0, c1, c2 per coordinate] about the centre, rms residuals
    (m,)."""
    m = t.shape[0] - w + 1
    idx = np.arange(m)[:, None] + np.arange(w)[None, :]
    centre = t[idx].mean(axis=1)
    tau = t[idx] - centre[:, None]                                  # (m, w)
    scale = np.maximum(np.abs(tau).max(axis=1), 1e-300)
    s = tau / scale[:, None]                                        # conditioned
    A = np.stack([np.ones_like(s), s, s * s], axis=-1)              # (m, w, 3)
    y = p[idx]                                                      # (m, w, 3)
    AtA = np.einsum('mwi,mwj->mij', A, A)
    Aty = np.einsum('mwi,mwc->mic', A, y)
    coef = np.linalg.solve(AtA, Aty)                                # (m, 3, 3)
    resid = y - np.einsum('mwi,mic->mwc', A, coef)
    rms = np.sqrt(np.mean(resid * resid, axis=(1, 2)))
    coef = coef / np.stack([np.ones_like(scale), scale, scale * scale], axis=-1)[:, :, None]
    return centre, coef, rms


def rates_from_positions(times: ArrayLike, positions: ArrayLike
                         ) -> tuple[NDArray[np.float64], ...]:
    """``(times, positions, velocities, accelerations)`` of stamped positions (N,) and
    (N, 3), N >= 3, times strictly increasing: the rates by the local fits, knots found
    on the way returned as two rows."""
    t = np.asarray(times, dtype=float)
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    n = t.shape[0]
    if n < 3 or p.shape[0] != n:
        raise InvalidParameterError('poses', n, 'need at least 3 stamped poses')
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise InvalidParameterError('poses', 'non-finite', 'stamps and positions must be finite')
    if np.any(np.diff(t) <= 0.0):
        raise InvalidParameterError('poses.header.stamp', 'non-increasing',
                                    'pose stamps must increase strictly')
    w = min(WINDOW, n)
    centre, coef, rms = _fits(t, p, w)
    m = centre.shape[0]
    tol = EXACT * max(1.0, float(np.abs(p).max()))
    # for each sample, the windows containing it: starts j in [i - w + 1, i]
    starts = np.arange(n)[:, None] - np.arange(w)[None, ::-1]       # (n, w), left to right
    valid = (starts >= 0) & (starts < m)
    cost = np.where(valid, rms[np.clip(starts, 0, m - 1)], np.inf)
    # ties (exact fits) go to the most central window: it is the best conditioned
    centred = np.abs(np.arange(w) - (w - 1) / 2.0)[None, :]
    best = starts[np.arange(n), np.argmin(cost + 1e-3 * tol * centred, axis=1)]

    def rates(j: NDArray[np.intp], ti: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        c = coef[j]                                                 # (k, 3, 3)
        dt = (ti - centre[j])[:, None]
        return c[:, 1, :] + 2.0 * c[:, 2, :] * dt, 2.0 * c[:, 2, :]

    vel, acc = rates(best, t)
    # knots: the window ending at i and the one starting at i both exact, accelerations
    # different
    rows_t, rows_p, rows_v, rows_a = [t], [p], [vel], [acc]
    inner = np.arange(w - 1, n - w + 1)
    if inner.size:
        left, right = inner - (w - 1), inner
        exact = (rms[left] <= tol) & (rms[right] <= tol)
        vl, al = rates(left, t[inner])
        vr, ar = rates(right, t[inner])
        jump = np.linalg.norm(al - ar, axis=1) > 1e-6 * np.maximum(
            1.0, np.linalg.norm(al, axis=1) + np.linalg.norm(ar, axis=1))
        knots = inner[exact & jump]
        if knots.size:
            k = np.searchsorted(inner, knots)
            acc[knots] = al[k]                  # the row itself: the left side
            vel[knots] = 0.5 * (vl[k] + vr[k])
            rows_t.append(t[knots])
            rows_p.append(p[knots])
            rows_v.append(vel[knots])
            rows_a.append(ar[k])
    T = np.concatenate(rows_t)
    order = np.argsort(T, kind='stable')        # a knot's right row after its left one
    return (T[order], np.concatenate(rows_p)[order], np.concatenate(rows_v)[order],
            np.concatenate(rows_a)[order])
