"""Objectives of a torque history and their exact gradients with respect to link lengths.

Each takes the sample times t (N,), torques tau (D, N, 3) [N m], joint rates qd (D, N, 3)
[rad/s] and, optionally, their link-length jacobians (D, N, 3, 3); it returns values (D,)
and gradients (D, 3) (or None). N counts rows: a knot of the profile is two rows at the
same instant (see :mod:`dimopt_ros.core.trajectory`).

Integrals use the trapezoidal rule over the rows. The interval between the two rows of a
knot has length zero and so carries zero weight: the rule integrates each smooth phase
on its own, with the one-sided values at its ends (O(dt^2) on each phase), and never
across the jump. ``peak`` looks at every row, so both sides of a knot.

- ``effort``: U = integral of (tau1^2 + tau2^2 + tau3^2) dt [N^2 m^2 s] (the paper's eq. 1)
- ``peak``: max |tau_i| over the path [N m]
- ``rms``: sqrt(U / (3 T)) [N m]
- ``energy``: integral of sum |tau_i qd_i| dt [J]
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from numpy.typing import NDArray

OBJECTIVES = ('effort', 'peak', 'rms', 'energy')


def trapezoid_weights(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Weights w with sum(w * f) = trapezoidal integral of samples f over t.

    ``t`` is non-decreasing; a zero-length interval (a knot's two rows) adds nothing, so
    the weights are the sum of each phase's own trapezoidal weights."""
    dt = np.diff(t)
    w = np.zeros_like(t)
    w[:-1] += 0.5 * dt
    w[1:] += 0.5 * dt
    return w


def objective(name: str, t: NDArray[np.float64], tau: NDArray[np.float64],
              qd: Optional[NDArray[np.float64]], dtau: Optional[NDArray[np.float64]] = None,
              dqd: Optional[NDArray[np.float64]] = None
              ) -> tuple[NDArray[np.float64], Optional[NDArray[np.float64]]]:
    """``(values (D,), gradients (D, 3) or None)`` of objective ``name`` (``qd`` may be None
    but for ``energy``)."""
    w = trapezoid_weights(t)
    grad: Optional[NDArray[np.float64]] = None
    if name in ('effort', 'rms'):
        val = np.einsum('n,dni,dni->d', w, tau, tau)
        if dtau is not None:
            grad = 2.0 * np.einsum('n,dni,dnij->dj', w, tau, dtau)
        if name == 'rms':
            scale = 1.0 / (3.0 * (t[-1] - t[0]))
            val = np.sqrt(val * scale)
            if grad is not None:
                grad = grad * (scale / (2.0 * np.maximum(val, 1e-300)))[:, None]
        return val, grad
    if name == 'peak':
        flat = np.abs(tau).reshape(tau.shape[0], -1)
        k = np.argmax(flat, axis=1)
        val = flat[np.arange(tau.shape[0]), k]
        if dtau is not None:
            d = dtau.reshape(tau.shape[0], -1, 3)[np.arange(tau.shape[0]), k]
            sign = np.sign(tau.reshape(tau.shape[0], -1)[np.arange(tau.shape[0]), k])
            grad = sign[:, None] * d
        return val, grad
    if name == 'energy':
        assert qd is not None, 'energy needs the joint rates qd'
        power = tau * qd
        val = np.einsum('n,dni->d', w, np.abs(power))
        if dtau is not None and dqd is not None:
            dpower = dtau * qd[..., None] + tau[..., None] * dqd
            grad = np.einsum('n,dni,dnij->dj', w, np.sign(power), dpower)
        return val, grad
    raise ValueError(f'objective={name!r}: must be one of {", ".join(OBJECTIVES)}')
