"""dimopt_msgs/DesignCandidate: written and read as CDR bytes (:mod:`.cdr`), validated
into the core's values.

A candidate asks one dynamics node (``evaluator``) to evaluate one design on one path;
what it asks for (the objective, its gradient, per-sample jacobians, the joint motion)
decides how lean the answer is.
"""
from __future__ import annotations

from typing import Any, NamedTuple, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.errors import InvalidParameterError
from ..core.evaluate import Material
from ..core.objective import OBJECTIVES
from .cdr import CdrReader, CdrWriter
from .names import safe_id

MAX_NODE_NAME = 256          # characters of a fully qualified node name, at most


class Want(NamedTuple):
    """What an answer must hold besides the torques."""

    objective: str = 'effort'
    gradient: bool = False
    jacobians: bool = False
    motion: bool = False


class CandidateData(NamedTuple):
    """A DesignCandidate's fields (its header's stamp in ns), as read from CDR bytes."""

    run_id: str
    candidate_id: int
    path_id: str
    path_digest: str
    evaluator: str
    link_lengths: NDArray[np.float64]
    mass_per_length: float
    radius: float
    gravity: float
    elbow: str
    payload_mass: float
    payload_inertia: NDArray[np.float64]
    want: Want
    stamp_ns: int = 0


def candidate_cdr(run_id: str, candidate_id: int, links: ArrayLike, material: Material,
                  path_id: str,
                  path_digest: str = '', evaluator: str = '', want: Want = Want(),
                  stamp_ns: int = 0) -> bytes:
    """The CDR bytes of one DesignCandidate, to publish as they are."""
    w = CdrWriter()
    w.header(stamp_ns)
    w.string(run_id)
    w.u32(int(candidate_id))
    w.string(path_id)
    w.string(path_digest)
    w.string(evaluator)
    w.f64_array(np.asarray(links, dtype=float).reshape(3))
    write_material_want(w, material, want)
    return w.bytes()


def write_material_want(w: CdrWriter, material: Material, want: Want) -> None:
    """The fields after the links, DesignCandidate's and CandidateBatch's."""
    w.f64(material.mass_per_length)
    w.f64(material.radius)
    w.f64(material.gravity)
    w.string(material.elbow)
    w.f64(material.payload_mass)
    w.f64_array(np.asarray(material.payload_inertia, dtype=float).reshape(3))
    w.string(want.objective)
    w.boolean(want.gradient)
    w.boolean(want.jacobians)
    w.boolean(want.motion)


def read_material_want(r: CdrReader
                       ) -> tuple[float, float, float, str, float, NDArray[np.float64], Want]:
    """The fields after the links: ``(mass_per_length, radius, gravity, elbow,
    payload_mass, payload_inertia, want)``, as CandidateData holds them."""
    return (r.f64('mass_per_length'), r.f64('radius'), r.f64('gravity'), r.string('elbow'),
            r.f64('payload_mass'), r.f64_array(3, 'payload_inertia'),
            Want(r.string('objective'), r.boolean('want_gradient'),
                 r.boolean('want_jacobians'), r.boolean('want_motion')))


def read_candidate(data: bytes) -> CandidateData:
    """Raises :class:`~dimopt_ros.wire.cdr.CdrError` naming the field that does not fit."""
    r = CdrReader(data, 'DesignCandidate')
    stamp, _ = r.header()
    out = CandidateData(
        r.string('run_id'), r.u32('candidate_id'), r.string('path_id'),
        r.string('path_digest'), r.string('evaluator'), r.f64_array(3, 'link_lengths'),
        *read_material_want(r), stamp)
    r.done()
    return out


def candidate_from_msg(msg: Any) -> CandidateData:
    """A DesignCandidate message object (rclpy) as :class:`CandidateData`."""
    return CandidateData(
        msg.run_id, int(msg.candidate_id), msg.path_id, msg.path_digest, msg.evaluator,
        np.asarray(msg.link_lengths, dtype=float), msg.mass_per_length, msg.radius,
        msg.gravity, msg.elbow, msg.payload_mass,
        np.asarray(msg.payload_inertia, dtype=float),
        Want(msg.objective, msg.want_gradient, msg.want_jacobians, msg.want_motion),
        msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec)


def candidate_to_msg(c: CandidateData) -> Any:
    """The rclpy message of :class:`CandidateData` (tests, tools)."""
    from dimopt_msgs.msg import DesignCandidate
    msg = DesignCandidate(
        run_id=c.run_id, candidate_id=int(c.candidate_id), path_id=c.path_id,
        path_digest=c.path_digest, evaluator=c.evaluator,
        link_lengths=np.asarray(c.link_lengths, dtype=float),
        mass_per_length=float(c.mass_per_length), radius=float(c.radius),
        gravity=float(c.gravity), elbow=c.elbow, payload_mass=float(c.payload_mass),
        payload_inertia=np.asarray(c.payload_inertia, dtype=float), objective=c.want.objective,
        want_gradient=c.want.gradient, want_jacobians=c.want.jacobians,
        want_motion=c.want.motion)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(c.stamp_ns), 10 ** 9)
    return msg


def check_ids(c: CandidateData) -> None:
    """The candidate's identifiers: safe run and path ids, a bounded evaluator name."""
    safe_id('run_id', c.run_id.split('#', 1)[0] if c.run_id.endswith('#ping') else c.run_id)
    safe_id('path_id', c.path_id)
    if len(c.evaluator) > MAX_NODE_NAME or len(c.path_digest) > 64:
        raise InvalidParameterError('evaluator', c.evaluator[:80], 'too long')


def candidate_values(c: CandidateData) -> tuple[NDArray[np.float64], Material]:
    """``(links (3,), material)`` of a candidate; raises InvalidParameterError naming the
    bad field (``link_lengths[1]``, ``gravity``, ``objective`` ...)."""
    return check_links(c.link_lengths)[0], material_of(c)


def check_links(values: ArrayLike) -> NDArray[np.float64]:
    """Designs' link lengths (3 per design, flat) as (D, 3); raises InvalidParameterError
    naming the first one not finite and > 0 (``link_lengths[4]``)."""
    links = np.asarray(values, dtype=float).reshape(-1)
    bad = np.flatnonzero(~(np.isfinite(links) & (links > 0.0)))
    if bad.size:
        raise InvalidParameterError(f'link_lengths[{bad[0]}]', float(links[bad[0]]),
                                    'must be finite and > 0')
    return links.reshape(-1, 3)


def material_of(c: CandidateData) -> Material:
    """The checked Material of a candidate's fields (and its objective checked); raises
    InvalidParameterError naming the bad field."""
    if c.want.objective not in OBJECTIVES:
        raise InvalidParameterError('objective', c.want.objective,
                                    f'must be one of {", ".join(OBJECTIVES)}')
    return Material(mass_per_length=c.mass_per_length, radius=c.radius,
                    gravity=c.gravity, elbow=c.elbow, payload_mass=c.payload_mass,
                    # Material checks that there are three
                    payload_inertia=cast('tuple[float, float, float]',
                                         tuple(float(v) for v in c.payload_inertia)))
