"""One call from designs to joint motion and torques: inverse kinematics + dynamics.

:func:`evaluate` takes D designs at once (a batch) and the N rows of a path (its
instants, each interior knot of the profile twice: see :mod:`dimopt_ros.core.trajectory`);
with ``gradient=True`` it also returns the exact derivatives of the joint rates and
torques with respect to the link lengths (forward-mode dual numbers through IK and
dynamics, carried as complex numbers: see :mod:`dimopt_ros.core.ad`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import ad
from .arm import ELBOWS, GRAVITY, MASS_PER_LENGTH, PAYLOAD_INERTIA, PAYLOAD_MASS, RADIUS, \
    Arm, check_payload_inertia
from .dynamics import newton_euler
from .errors import InvalidParameterError
from .kinematics import PathGeometry, dual_geometry, inverse_kinematics, path_geometry, \
    raise_unreachable, reach_violations
from .settings import check_settings, setting
from .trajectory import Path
from .validate import choice

BACKENDS = ('numpy', 'pinocchio')


@dataclass(frozen=True)
class Material:
    """Everything about a design but its link lengths: the link material, gravity, the
    inverse-kinematics branch and the payload.

    The links are uniform solid cylinders of ``mass_per_length`` and ``radius``. The
    payload is a rigid body centred on the tool point (the end of link 3) of mass
    ``payload_mass``; ``payload_inertia`` = (Ixx, Iyy, Izz) are its principal moments
    about its centre along link 3's frame: x along link 3, y parallel to the joint axes
    of joints 2 and 3 (y1), z = x cross y in the arm's plane (see
    :mod:`dimopt_ros.core.arm`). A point mass has (0, 0, 0); a solid sphere of radius
    R has 2/5 m R^2 on each axis.
    """

    mass_per_length: float = setting(1.0, **MASS_PER_LENGTH)
    radius: float = setting(0.1, **RADIUS)
    gravity: float = setting(0.0, **GRAVITY)
    elbow: str = setting('up', 'inverse-kinematics branch (up: theta3 <= 0)',
                         choices=ELBOWS)
    payload_mass: float = setting(0.0, **PAYLOAD_MASS)
    payload_inertia: tuple[float, float, float] = setting((0.0, 0.0, 0.0), **PAYLOAD_INERTIA)

    def __post_init__(self) -> None:
        check_settings(self)
        check_payload_inertia(self.payload_inertia)

    def arm(self, links: Union[Sequence[float], NDArray[np.float64]]) -> Arm:
        return Arm.from_links(list(map(float, links)), mass_per_length=self.mass_per_length,
                              radius=self.radius, gravity=self.gravity,
                              payload_mass=self.payload_mass,
                              payload_inertia=self.payload_inertia)


@dataclass(frozen=True)
class Evaluation:
    """Joint motion and torques of D designs along one path of N rows (``times`` (N,),
    a knot's instant twice: same q and qd, its left and right qdd and tau).

    ``q``/``qd``/``qdd`` [rad, rad/s, rad/s^2] and ``tau`` [N m] are (D, N, 3);
    ``dqd`` and ``dtau`` are (D, N, 3, 3) with [..., i, j] = d(.)_i / d a_j, or None.
    Rows of infeasible designs are zero; ``reasons[i]`` says why design i is infeasible.
    """

    links: NDArray[np.float64]
    times: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    tau: NDArray[np.float64]
    dqd: Optional[NDArray[np.float64]]
    dtau: Optional[NDArray[np.float64]]
    feasible: NDArray[np.bool_]
    reasons: tuple[str, ...]


def check_links(links: ArrayLike) -> NDArray[np.float64]:
    """Links as a (D, 3) float array of positive finite lengths; raise naming the bad one."""
    arr = np.asarray(links, dtype=float)
    arr = arr.reshape(1, -1) if arr.ndim == 1 else arr
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InvalidParameterError('links', np.shape(links), 'must be D x 3 lengths')
    bad = ~np.isfinite(arr) | (arr <= 0.0)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise InvalidParameterError(f'a{j + 1}', float(arr[i, j]), 'must be finite and > 0')
    return arr


def evaluate(path: Path, links: ArrayLike, material: Material = Material(), gradient: bool = False,
             backend: str = 'numpy', margin: float = 0.0, strict: bool = False) -> Evaluation:
    """Inverse kinematics and dynamics of designs ``links`` (D x 3 or 3) along ``path``.

    ``margin`` is the fraction of reach kept clear of the stretched and folded
    configurations. Designs that cannot follow the path are flagged in ``feasible``, or
    with ``strict=True`` raise :class:`~dimopt_ros.core.errors.UnreachableError` for the
    first bad sample. A path sample on the z0 axis always raises.
    """
    choice('backend', backend, BACKENDS)
    links = check_links(links)
    geo = path_geometry(path)
    feasible, details = reach_violations(path, links, margin)
    if strict and not feasible.all():
        detail = details[int(np.flatnonzero(~feasible)[0])]
        assert detail is not None            # an infeasible design has its violation
        raise_unreachable(path, detail)
    reasons = tuple('' if d is None else
                    f'{d[0]} at sample {d[1]} (t={path.times[d[1]]:.6g} s): distance '
                    f'{d[2]:.6g} m, limit {d[3]:.6g} m' for d in details)
    if backend == 'pinocchio':
        return _evaluate_pinocchio(path, geo, links, material, feasible, reasons)
    D, N = links.shape[0], path.samples
    if gradient:        # complex-step duals: 3 copies of the batch, one per d/da_j
        cols, geo = ad.seed(links), dual_geometry(path)
    else:
        cols = (links[:, 0:1], links[:, 1:2], links[:, 2:3])
    motion = inverse_kinematics(geo, geo.z, geo.zd, geo.zdd, *cols, material.elbow)
    tau = newton_euler(motion, *cols, material.mass_per_length, material.radius,
                       material.gravity, material.payload_mass, material.payload_inertia)

    def stack(comps: Sequence[ad.Batch]) -> NDArray[np.float64]:
        out = np.empty((D, N, 3))
        for i, c in enumerate(comps):
            out[:, :, i] = ad.primal(c)
        return out

    out: dict[str, Any] = dict(
        q=stack(motion.q), qd=stack(motion.qd), qdd=stack(motion.qdd), tau=stack(tau),
        dqd=ad.jacobian(motion.qd, D, N) if gradient else None,
        dtau=ad.jacobian(tau, D, N) if gradient else None)
    if not feasible.all():
        for arr in out.values():
            if arr is not None:
                arr[~feasible] = 0.0
    return Evaluation(links, path.times, feasible=feasible, reasons=reasons, **out)


def _evaluate_pinocchio(path: Path, geo: PathGeometry, links: NDArray[np.float64],
                        material: Material, feasible: NDArray[np.bool_],
                        reasons: tuple[str, ...]) -> Evaluation:
    from .pinocchio_backend import rnea_torques
    D, N = links.shape[0], path.samples
    q = np.zeros((D, N, 3))
    qd, qdd, tau = np.zeros_like(q), np.zeros_like(q), np.zeros_like(q)
    for i in np.flatnonzero(feasible):
        a1, a2, a3 = links[i]
        motion = inverse_kinematics(geo, geo.z, geo.zd, geo.zdd, a1, a2, a3, material.elbow)
        for arr, comps in ((q, motion.q), (qd, motion.qd), (qdd, motion.qdd)):
            arr[i] = np.stack([np.broadcast_to(c, (1, N))[0] for c in comps], axis=-1)
        tau[i] = rnea_torques(material.arm(links[i]), q[i], qd[i], qdd[i])
    return Evaluation(links, path.times, q, qd, qdd, tau, None, None, feasible, reasons)
