"""dimopt_msgs/TorqueProfile: written and read as CDR bytes (:mod:`.cdr`), checked against
the path it answers for.

A lean answer (what the optimiser asks for by default) holds the torques, the objective,
its gradient and the peak torques; the joint motion and per-sample jacobians only when
asked (:class:`~dimopt_ros.wire.candidates.Want`).
"""
from __future__ import annotations

from typing import Any, NamedTuple, Optional, Sequence, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.errors import InvalidParameterError
from .candidates import CandidateData, Want
from .cdr import CdrReader, CdrWriter

_NONE = np.zeros(0)
Floats = NDArray[np.float64]        # a flat float64[] field, as on the wire


class ProfileData(NamedTuple):
    """A TorqueProfile's fields, arrays flat as on the wire; ``raw`` the CDR bytes it was
    read from (b'' if built here)."""

    run_id: str
    candidate_id: int
    path_id: str
    evaluator: str
    link_lengths: Floats
    times: Floats
    positions: Floats
    velocities: Floats
    accelerations: Floats
    torques: Floats
    torque_jacobian: Floats
    objective: float
    gradient: Floats
    peak_torque: Floats
    feasible: bool
    reason: str
    stamp_ns: int = 0
    raw: bytes = b''


def profile_cdr(p: ProfileData) -> bytes:
    """The CDR bytes of one TorqueProfile."""
    w = CdrWriter()
    w.header(int(p.stamp_ns))
    w.string(p.run_id)
    w.u32(int(p.candidate_id))
    w.string(p.path_id)
    w.string(p.evaluator)
    w.f64_array(np.asarray(p.link_lengths, dtype=float).reshape(3))
    for a in (p.times, p.positions, p.velocities, p.accelerations, p.torques,
              p.torque_jacobian):
        w.f64_sequence(a)
    w.f64(float(p.objective))
    w.f64_sequence(p.gradient)
    w.f64_array(np.asarray(p.peak_torque, dtype=float).reshape(3))
    w.boolean(bool(p.feasible))
    w.string(p.reason)
    return w.bytes()


def read_profile(data: bytes) -> ProfileData:
    """Raises :class:`~dimopt_ros.wire.cdr.CdrError` naming the field that does not fit;
    the arrays are views of ``data`` (checked by :func:`check_profile`)."""
    r = CdrReader(data, 'TorqueProfile')
    stamp, _ = r.header()
    head = (r.string('run_id'), r.u32('candidate_id'), r.string('path_id'),
            r.string('evaluator'), r.f64_array(3, 'link_lengths'))
    arrays = cast('tuple[Floats, Floats, Floats, Floats, Floats, Floats]', tuple(
        r.f64_sequence(name) for name in (
            'times', 'positions', 'velocities', 'accelerations', 'torques', 'torque_jacobian')))
    out = ProfileData(*head, *arrays, r.f64('objective'), r.f64_sequence('gradient'),
                      r.f64_array(3, 'peak_torque'), r.boolean('feasible'),
                      r.string('reason'), stamp, bytes(data))
    r.done()
    return out


def profile_from_msg(msg: Any) -> ProfileData:
    """A TorqueProfile message object (rclpy) as :class:`ProfileData`."""
    def arr(a: ArrayLike) -> Floats:
        return np.asarray(a, dtype=float)
    return ProfileData(msg.run_id, int(msg.candidate_id), msg.path_id, msg.evaluator,
                       arr(msg.link_lengths), arr(msg.times), arr(msg.positions),
                       arr(msg.velocities), arr(msg.accelerations), arr(msg.torques),
                       arr(msg.torque_jacobian), float(msg.objective), arr(msg.gradient),
                       arr(msg.peak_torque), bool(msg.feasible), msg.reason,
                       msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec)


def answer(c: CandidateData, evaluator: str, rows: int, tau: Optional[ArrayLike],
           objective: float, gradient: Optional[ArrayLike], peak: ArrayLike, feasible: bool,
           reason: str = '', times: Optional[ArrayLike] = None, q: Optional[ArrayLike] = None,
           qd: Optional[ArrayLike] = None, qdd: Optional[ArrayLike] = None,
           dtau: Optional[ArrayLike] = None, stamp_ns: int = 0) -> ProfileData:
    """The answer to candidate ``c``: what it asked for of the given arrays (per-row
    (rows, 3) arrays, dtau (rows, 3, 3)); only the reason if infeasible."""
    want = c.want

    def flat(a: Optional[ArrayLike], needed: bool) -> Floats:
        return np.ascontiguousarray(a, dtype=float).ravel() if needed and a is not None \
            else _NONE
    ok = bool(feasible)
    motion = ok and want.motion
    return ProfileData(
        c.run_id, int(c.candidate_id), c.path_id, evaluator,
        np.asarray(c.link_lengths, dtype=float), flat(times, motion), flat(q, motion),
        flat(qd, ok and (motion or want.objective == 'energy')), flat(qdd, motion),
        flat(tau, ok), flat(dtau, ok and want.jacobians), float(objective) if ok else 0.0,
        flat(gradient, ok and want.gradient),
        np.asarray(peak, dtype=float).reshape(3) if ok else np.zeros(3), ok,
        reason, int(stamp_ns))


UNKNOWN_PATH = 'unknown path'    # how the reason of an answer naming a path not held begins


def infeasible(c: CandidateData, evaluator: str, reason: str) -> ProfileData:
    """The answer to a candidate that cannot be evaluated (malformed, unknown path)."""
    return answer(c, evaluator, 0, None, 0.0, None, np.zeros(3), False, reason)


def check_profile(p: ProfileData, rows: int, want: Want,
                  gradient_optional: bool = True) -> None:
    """A feasible answer's arrays against the path (``rows`` rows) and the candidate's
    ``want``: sizes and finiteness; raises InvalidParameterError naming the field. The
    gradient and the jacobians may be left out (an evaluator of another stack without
    them) unless ``gradient_optional`` is False."""
    if not p.feasible:
        return
    needs = [('torques', 3)]
    if want.objective == 'energy' or want.motion:
        needs.append(('velocities', 3))
    if want.motion:
        needs += [('positions', 3), ('accelerations', 3)]
    if want.jacobians and p.torque_jacobian.size:     # none: an evaluator without them
        needs.append(('torque_jacobian', 9))
    for name, per in needs:
        a = getattr(p, name)
        if a.size != per * rows:
            raise InvalidParameterError(name, int(a.size),
                                        f'must hold {per} values per row ({per * rows})')
        if not np.isfinite(a).all():
            raise InvalidParameterError(name, 'non-finite', 'must be finite')
    if p.gradient.size or not gradient_optional:
        if want.gradient and p.gradient.size != 3:
            raise InvalidParameterError('gradient', int(p.gradient.size), 'must hold 3 values')
        if not np.isfinite(p.gradient).all():
            raise InvalidParameterError('gradient', 'non-finite', 'must be finite')
    if not np.isfinite(p.objective):
        raise InvalidParameterError('objective', p.objective, 'must be finite')


def stack(profiles: Sequence[ProfileData], field: str, rows: int, per: int
          ) -> Optional[NDArray[np.float64]]:
    """Field ``field`` of feasible profiles as a (D, rows, per) array (per = 3 or 9:
    (D, rows, 3, 3)); None if any lacks it."""
    arrays = [getattr(p, field) for p in profiles]
    if not arrays or any(a.size != rows * per for a in arrays):
        return None
    out = np.stack(arrays).reshape(len(arrays), rows, 3, -1)
    return out[..., 0] if per == 3 else out


def profile_to_msg(p: ProfileData) -> Any:
    """The rclpy message of :class:`ProfileData`."""
    from dimopt_msgs.msg import TorqueProfile
    msg = TorqueProfile(run_id=p.run_id, candidate_id=int(p.candidate_id), path_id=p.path_id,
                        evaluator=p.evaluator, objective=float(p.objective),
                        feasible=bool(p.feasible), reason=p.reason)
    for name in ('link_lengths', 'times', 'positions', 'velocities', 'accelerations',
                 'torques', 'torque_jacobian', 'gradient', 'peak_torque'):
        setattr(msg, name, np.asarray(getattr(p, name), dtype=float))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(p.stamp_ns), 10 ** 9)
    return msg
