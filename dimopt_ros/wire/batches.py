"""dimopt_msgs/CandidateBatch and ProfileBatch: a round's candidates for one dynamics node
and path in one message, and its answers in one message, written and read as CDR bytes
(:mod:`.cdr`).

A batch is its designs' DesignCandidates (TorqueProfiles) stacked: it is read into one
:class:`~.candidates.CandidateData` (:class:`~.profiles.ProfileData`) per design, the same
values a per-design message gives, so that every check, and the recording, are those of
single messages. What it saves is the cost of a message per design on both sides (its
encoding, DDS's delivery, its decoding), most of a round of many designs at N = 101
(``bench/bench_graph.py`` prints the ablation: parameter ``batches``).
"""
from __future__ import annotations

from typing import NamedTuple, Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.errors import InvalidParameterError
from ..core.evaluate import Material
from .candidates import (CandidateData, Want, check_links, material_of, read_material_want,
                         write_material_want)
from .cdr import CdrError, CdrReader, CdrWriter
from .profiles import ProfileData

MAX_DESIGNS = 1024           # designs in one batch, at most (a round of more: several)
MAX_REASON = 1000            # characters of a reason kept in an answer
_NONE = np.zeros(0)


class BatchData(NamedTuple):
    """A CandidateBatch: the fields its designs share (``head``: candidate id and links
    those of its first design), its candidate ids and its designs (D x 3 [m])."""

    head: CandidateData
    ids: NDArray[np.uint32]
    links: NDArray[np.float64]

    def candidates(self) -> list[CandidateData]:
        """One CandidateData per design, as its DesignCandidate would be read."""
        return [self.head._replace(candidate_id=int(i), link_lengths=L)
                for i, L in zip(self.ids, self.links)]

    def values(self) -> tuple[NDArray[np.float64], Material]:
        """``(links (D, 3), material)``; raises InvalidParameterError naming the bad field
        (``link_lengths[4]``, ``gravity``, ...)."""
        return check_links(self.links.reshape(-1)), material_of(self.head)


def batch_cdr(run_id: str, ids: ArrayLike, links: ArrayLike, material: Material,
              path_id: str, path_digest: str = '', evaluator: str = '', want: Want = Want(),
              stamp_ns: int = 0) -> bytes:
    """The CDR bytes of one CandidateBatch (designs ``links``, D x 3 [m])."""
    w = CdrWriter()
    w.header(stamp_ns)
    w.string(run_id)
    w.u32_sequence(ids)
    w.string(path_id)
    w.string(path_digest)
    w.string(evaluator)
    w.f64_sequence(np.asarray(links, dtype=float).reshape(-1))
    write_material_want(w, material, want)
    return w.bytes()


def read_batch(data: bytes) -> BatchData:
    """Raises :class:`~dimopt_ros.wire.cdr.CdrError` naming the field that does not fit
    (also: no design, more than :data:`MAX_DESIGNS`, links not 3 per candidate id)."""
    r = CdrReader(data, 'CandidateBatch')
    stamp, _ = r.header()
    run_id = r.string('run_id')
    ids = r.u32_sequence('candidate_ids')
    path_id, digest, evaluator = r.string('path_id'), r.string('path_digest'), \
        r.string('evaluator')
    links = r.f64_sequence('link_lengths')
    rest = read_material_want(r)
    r.done()
    if not 1 <= ids.size <= MAX_DESIGNS:
        raise CdrError(f'CandidateBatch.candidate_ids: {ids.size} designs (1 to '
                       f'{MAX_DESIGNS})')
    if links.size != 3 * ids.size:
        raise CdrError(f'CandidateBatch.link_lengths: {links.size} values for {ids.size} '
                       'designs (3 each)')
    designs = links.reshape(-1, 3)
    head = CandidateData(run_id, int(ids[0]), path_id, digest, evaluator, designs[0], *rest,
                         stamp)
    return BatchData(head, ids, designs)


class Answers(NamedTuple):
    """What a dynamics node answers a batch's designs with (per-row arrays D x R x 3,
    ``dtau`` D x R x 3 x 3; None where not computed)."""

    feasible: NDArray[np.bool_]
    reasons: Sequence[str]
    objective: NDArray[np.float64]
    peak: NDArray[np.float64]
    gradient: Optional[NDArray[np.float64]]
    tau: Optional[NDArray[np.float64]]
    q: Optional[NDArray[np.float64]] = None
    qd: Optional[NDArray[np.float64]] = None
    qdd: Optional[NDArray[np.float64]] = None
    dtau: Optional[NDArray[np.float64]] = None


def profile_batch_cdr(c: CandidateData, ids: ArrayLike, links: ArrayLike,
                      evaluator: str, rows: int, a: Answers,
                      times: Optional[ArrayLike] = None, stamp_ns: int = 0) -> bytes:
    """The CDR bytes of one ProfileBatch: the answers ``a`` to designs ``links`` (ids
    ``ids``) of batch ``c`` (its head) on a path of ``rows`` rows; what ``c.want`` asks for
    of them, as :func:`~.profiles.answer` gives it for one design."""
    want, feasible = c.want, np.asarray(a.feasible, dtype=bool)
    D = feasible.size

    def rows_of(x: Optional[ArrayLike], needed: bool) -> ArrayLike:
        if not needed or x is None or not feasible.any():
            return _NONE
        return np.where(feasible[:, None, None], np.asarray(x, dtype=float).reshape(D, rows, -1),
                        0.0)
    w = CdrWriter()
    w.header(int(stamp_ns))
    w.string(c.run_id)
    w.string(c.path_id)
    w.string(evaluator)
    w.u32(int(rows))
    w.u32_sequence(ids)
    w.f64_sequence(np.asarray(links, dtype=float).reshape(-1))
    w.bool_sequence(feasible)
    w.string_sequence([r[:MAX_REASON] if not ok else '' for r, ok in zip(a.reasons, feasible)])
    w.f64_sequence(np.where(feasible, a.objective, 0.0))
    w.f64_sequence(np.where(feasible[:, None], a.peak, 0.0))
    w.f64_sequence(np.where(feasible[:, None], a.gradient, 0.0)
                   if want.gradient and a.gradient is not None and feasible.any() else _NONE)
    w.f64_sequence(times if want.motion and times is not None and feasible.any() else _NONE)
    w.f64_sequence(rows_of(a.q, want.motion))
    w.f64_sequence(rows_of(a.qd, want.motion or want.objective == 'energy'))
    w.f64_sequence(rows_of(a.qdd, want.motion))
    w.f64_sequence(rows_of(a.tau, True))
    w.f64_sequence(rows_of(a.dtau, want.jacobians))
    return w.bytes()


def refused_batch_cdr(c: CandidateData, ids: ArrayLike, links: ArrayLike,
                      evaluator: str, reason: str) -> bytes:
    """Every design of a batch answered infeasible with ``reason`` (malformed, unknown
    path; a ping's answer: ``reason`` 'ping')."""
    D = np.size(ids)
    return profile_batch_cdr(c, ids, links, evaluator, 0, Answers(
        np.zeros(D, dtype=bool), [reason] * D, np.zeros(D), np.zeros((D, 3)), None, None))


def read_profile_batch(data: bytes) -> list[ProfileData]:
    """One ProfileData per design of a ProfileBatch, each what its TorqueProfile would
    hold (arrays: views of ``data``; ``raw`` b''); raises CdrError naming the field whose
    size does not fit the batch's designs and rows."""
    r = CdrReader(data, 'ProfileBatch')
    stamp, _ = r.header()
    run_id, path_id, evaluator = r.string('run_id'), r.string('path_id'), r.string('evaluator')
    rows = r.u32('rows')
    ids = r.u32_sequence('candidate_ids')
    D = ids.size
    links = _sized(r, 'link_lengths', (3 * D,))
    feasible = r.bool_sequence('feasible')
    reasons = r.string_sequence('reasons')
    objective = _sized(r, 'objective', (D,))
    peak = _sized(r, 'peak_torque', (3 * D,))
    gradient = _sized(r, 'gradient', (0, 3 * D))
    times = _sized(r, 'times', (0, rows))
    per_row = {name: _sized(r, name, (0, per * D * rows)) for name, per in (
        ('positions', 3), ('velocities', 3), ('accelerations', 3), ('torques', 3),
        ('torque_jacobian', 9))}
    r.done()
    if not 1 <= D <= MAX_DESIGNS or feasible.size != D or len(reasons) != D:
        raise CdrError(f'ProfileBatch: {D} candidate ids, {feasible.size} feasible, '
                       f'{len(reasons)} reasons (1 to {MAX_DESIGNS}, all the same)')
    out = []
    for i in range(D):
        ok = bool(feasible[i])

        def take(a: NDArray[np.float64], per: int, i: int = i, ok: bool = ok
                 ) -> NDArray[np.float64]:
            return a[i * per:(i + 1) * per] if ok and a.size else _NONE
        out.append(ProfileData(
            run_id, int(ids[i]), path_id, evaluator, links[3 * i:3 * i + 3],
            times if ok else _NONE, take(per_row['positions'], 3 * rows),
            take(per_row['velocities'], 3 * rows), take(per_row['accelerations'], 3 * rows),
            take(per_row['torques'], 3 * rows), take(per_row['torque_jacobian'], 9 * rows),
            float(objective[i]) if ok else 0.0, take(gradient, 3),
            peak[3 * i:3 * i + 3] if ok else np.zeros(3), ok, reasons[i], stamp, b''))
    return out


def _sized(r: CdrReader, name: str, sizes: tuple[int, ...]) -> NDArray[np.float64]:
    a = r.f64_sequence(name)
    if a.size not in sizes:
        raise CdrError(f'ProfileBatch.{name}: {a.size} values (must be '
                       f'{" or ".join(map(str, sizes))})')
    return a


def check_batch_ids(b: BatchData) -> None:
    """Candidate ids of a batch are distinct."""
    if np.unique(b.ids).size != b.ids.size:
        raise InvalidParameterError('candidate_ids', 'repeated', 'must be distinct')
