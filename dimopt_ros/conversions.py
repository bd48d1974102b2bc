"""Every conversion between dimopt_msgs / common messages and the core's arrays.

``*_to_msg`` build messages; ``*_from_msg`` validate and raise
:class:`~dimopt_ros.core.errors.InvalidParameterError` naming the bad field.
"""
from __future__ import annotations

import array
import functools
import json
import struct
from typing import Iterable, NamedTuple, Optional

import numpy as np
from builtin_interfaces.msg import Time
from dimopt_msgs.msg import (CartesianPath, DesignCandidate, EvaluatedDesign,
                             OptimizationResult,
                             OptimizationStatus, TorqueProfile)
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Path as NavPath
from rclpy.serialization import deserialize_message

from .cdr import (ENCAPSULATION_LE, CdrError, CdrLayout, CdrReader, CdrWriter, LayoutCache,
                  MarkingReader)
from .core.errors import InvalidParameterError
from .core.evaluate import Evaluation, Material
from .core.search import SearchResult
from .core.trajectory import MAX_SAMPLES, PathSpec, Path, path_from_arrays
from .core.validate import finite

JOINT_NAMES = ('joint1', 'joint2', 'joint3')


# -- time ---------------------------------------------------------------------------------
def time_to_msg(seconds: float) -> Time:
    sec = int(np.floor(seconds))
    return Time(sec=sec, nanosec=min(int(round((seconds - sec) * 1e9)), 999_999_999))


def time_from_msg(t: Time) -> float:
    return t.sec + t.nanosec * 1e-9


# -- paths ------------------------------------------------------------------------------
def path_to_msg(path: Path, path_id: str, frame_id: str = 'base_link',
                stamp: float = 0.0) -> CartesianPath:
    msg = CartesianPath(path_id=path_id)
    msg.header.frame_id = frame_id
    msg.header.stamp = time_to_msg(stamp)
    if path.spec is not None:
        T, v, A = path.spec.timing()
        msg.profile = path.spec.profile
        msg.start = Point(x=path.spec.start[0], y=path.spec.start[1], z=path.spec.start[2])
        msg.goal = Point(x=path.spec.goal[0], y=path.spec.goal[1], z=path.spec.goal[2])
        msg.duration, msg.peak_speed, msg.acceleration = T, v, A
    msg.times = path.times
    msg.positions = path.positions.ravel()
    msg.velocities = path.velocities.ravel()
    msg.accelerations = path.accelerations.ravel()
    return msg


def path_from_msg(msg: CartesianPath) -> Path:
    """The path of a message; its spec is rebuilt from start/goal/profile when they are
    consistent with the samples (a straight line), else None."""
    n = len(msg.times)
    if n > MAX_SAMPLES:
        raise InvalidParameterError('times', n, f'more than {MAX_SAMPLES} samples')
    path = path_from_arrays(msg.times, msg.positions, msg.velocities, msg.accelerations)
    spec = None
    start = (msg.start.x, msg.start.y, msg.start.z)
    goal = (msg.goal.x, msg.goal.y, msg.goal.z)
    if msg.profile and np.allclose(path.positions[0], start) and \
            np.allclose(path.positions[-1], goal):
        kw = {'duration': msg.duration} if msg.profile == 'triangular' else \
            {'duration': msg.duration, 'acceleration': msg.acceleration}
        spec = PathSpec(start, goal, samples=n, profile=msg.profile, **kw)
    return Path(spec, path.times, path.positions, path.velocities, path.accelerations)


def path_to_nav(path: Path, frame_id: str = 'base_link', stamp: float = 0.0) -> NavPath:
    """A nav_msgs/Path for RViz/Foxglove; pose stamps are ``stamp`` + the sample time."""
    msg = NavPath()
    msg.header.frame_id = frame_id
    msg.header.stamp = time_to_msg(stamp)
    for t, p in zip(path.times, path.positions):
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        pose.header.stamp = time_to_msg(stamp + float(t))
        pose.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def path_from_nav(msg: NavPath) -> Path:
    """A path from another planner's stamped poses: times from the stamps, velocities and
    accelerations by second-order central differences (np.gradient)."""
    n = len(msg.poses)
    if n < 3:
        raise InvalidParameterError('poses', n, 'need at least 3 stamped poses')
    if n > MAX_SAMPLES:
        raise InvalidParameterError('poses', n, f'more than {MAX_SAMPLES} poses')
    t = np.array([time_from_msg(p.header.stamp) for p in msg.poses])
    pos = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                    for p in msg.poses])
    if np.any(np.diff(t) <= 0.0):
        raise InvalidParameterError('poses.header.stamp', 'non-increasing',
                                    'pose stamps must increase strictly')
    vel = np.gradient(pos, t, axis=0, edge_order=2)
    acc = np.gradient(vel, t, axis=0, edge_order=2)
    return path_from_arrays(t - t[0], pos, vel, acc)


# -- candidates -------------------------------------------------------------------------
class CandidateData(NamedTuple):
    """A DesignCandidate's fields (header left out), as read from its CDR bytes."""
    run_id: str
    candidate_id: int
    path_id: str
    evaluator: str
    link_lengths: np.ndarray
    mass_per_length: float
    radius: float
    gravity: float
    elbow: str
    want_gradient: bool


def candidate_to_msg(run_id: str, candidate_id: int, links, material: Material,
                     path_id: str = '', evaluator: str = '',
                     want_gradient: bool = False) -> DesignCandidate:
    return DesignCandidate(run_id=run_id, candidate_id=int(candidate_id), path_id=path_id,
                           evaluator=evaluator,
                           link_lengths=np.asarray(links, dtype=float),
                           mass_per_length=material.mass_per_length,
                           radius=material.radius, gravity=material.gravity,
                           elbow=material.elbow, want_gradient=want_gradient)


def _header(w: CdrWriter, stamp_ns: int = 0, frame_id: str = '') -> None:
    """A std_msgs/Header."""
    w.i32(stamp_ns // 10 ** 9)
    w.u32(stamp_ns % 10 ** 9)
    w.string(frame_id)


def _read_header(r: CdrReader) -> int:
    """The header's stamp [ns] (its frame id is read past)."""
    stamp = r.i32('header.stamp.sec') * 10 ** 9 + r.u32('header.stamp.nanosec')
    r.string('header.frame_id')
    return stamp


def candidate_to_cdr(run_id: str, candidate_id: int, links, material: Material,
                     path_id: str = '', evaluator: str = '',
                     want_gradient: bool = False) -> bytes:
    """The CDR bytes of :func:`candidate_to_msg`'s message, to publish as they are."""
    return candidates_to_cdr(run_id, [candidate_id], np.reshape(links, (1, 3)), material,
                             path_id, evaluator, want_gradient)[0]


@functools.lru_cache(maxsize=64)
def _candidate_template(run_id: str, material: Material, path_id: str, evaluator: str,
                        want_gradient: bool) -> tuple[bytes, int, int]:
    """A DesignCandidate's CDR bytes with id 0 and zero links; the offsets of the id and
    the links. One per run, path, material and evaluator: made once, filled per design."""
    w = CdrWriter()
    _header(w)
    w.string(run_id)
    w.u32(0)
    at_id = len(w.buf) - 4
    w.string(path_id)
    w.string(evaluator)
    w.f64_array(np.zeros(3))
    at_links = len(w.buf) - 24
    w.f64(material.mass_per_length)
    w.f64(material.radius)
    w.f64(material.gravity)
    w.string(material.elbow)
    w.boolean(want_gradient)
    return bytes(w.buf), at_id, at_links


_U32 = struct.Struct('<I')
_F64 = struct.Struct('<d')
_LINKS = struct.Struct('<3d')


def candidates_to_cdr(run_id: str, candidate_ids, links, material: Material,
                      path_id: str = '', evaluator: str = '',
                      want_gradient: bool = False) -> list[bytes]:
    """:func:`candidate_to_cdr` of designs ``links`` (D x 3) with ids ``candidate_ids``:
    one template, the ids and links filled for all at once."""
    template, at_id, at_links = _candidate_template(run_id, material, path_id, evaluator,
                                                    bool(want_gradient))
    links = np.asarray(links, dtype=float)
    if len(candidate_ids) == 1:      # a sequential search's step: no numpy rows
        data = bytearray(template)
        _U32.pack_into(data, at_id, int(candidate_ids[0]))
        _LINKS.pack_into(data, at_links, *links.reshape(3).tolist())
        return [bytes(data)]
    rows = np.empty((len(candidate_ids), len(template)), dtype=np.uint8)
    rows[:] = np.frombuffer(template, dtype=np.uint8)
    fields = rows.view(np.dtype({'names': ['id', 'links'], 'formats': ['<u4', ('<f8', 3)],
                                 'offsets': [at_id, at_links], 'itemsize': len(template)}))
    fields['id'][:, 0] = candidate_ids
    fields['links'][:, 0] = links
    return [r.tobytes() for r in rows]


_CANDIDATE_VALUES = ('header.stamp.sec', 'header.stamp.nanosec', 'candidate_id',
                     'link_lengths')
_CANDIDATE_LAYOUTS = LayoutCache()


def _candidate_layout(data: bytes) -> CdrLayout:
    r = MarkingReader(data, 'DesignCandidate')
    _read_header(r)
    c = CandidateData(r.string('run_id'), r.u32('candidate_id'), r.string('path_id'),
                      r.string('evaluator'), r.f64_array(3, 'link_lengths'),
                      r.f64('mass_per_length'), r.f64('radius'), r.f64('gravity'),
                      r.string('elbow'), r.boolean('want_gradient'))
    return _CANDIDATE_LAYOUTS.add(CdrLayout(r, _CANDIDATE_VALUES, c))


def candidate_from_cdr(data: bytes) -> CandidateData:
    """Raises :class:`~dimopt_ros.cdr.CdrError` naming the field that does not fit. A
    candidate laid out as one read before (one run's batch) is read from that layout."""
    layout = _CANDIDATE_LAYOUTS.find(data) or _candidate_layout(data)
    return layout.message._replace(
        candidate_id=_U32.unpack_from(data, layout.at['candidate_id'][0])[0],
        link_lengths=np.frombuffer(data, '<f8', 3, layout.at['link_lengths'][0]))


def candidate_from_msg(msg: DesignCandidate) -> tuple[np.ndarray, Material]:
    """``(links (3,), material)``; raises naming the bad field."""
    links = np.asarray(msg.link_lengths, dtype=float)
    for j, a in enumerate(links):
        if not np.isfinite(a) or a <= 0.0:
            raise InvalidParameterError(f'link_lengths[{j}]', float(a),
                                        'must be finite and > 0')
    for name in ('mass_per_length', 'radius', 'gravity'):
        finite(name, getattr(msg, name))
    return links, Material(mass_per_length=msg.mass_per_length, radius=msg.radius,
                           gravity=msg.gravity, elbow=msg.elbow)


@functools.lru_cache(maxsize=64)
def _material(mass_per_length: float, radius: float, gravity: float, elbow: str) -> Material:
    """A candidate's material; raises naming the bad field (as :func:`candidate_from_msg`)."""
    for name, value in (('mass_per_length', mass_per_length), ('radius', radius),
                        ('gravity', gravity)):
        finite(name, value)
    return Material(mass_per_length=mass_per_length, radius=radius, gravity=gravity,
                    elbow=elbow)


def candidate_groups(candidates) -> tuple[dict, list]:
    """Candidates (DesignCandidate or CandidateData) grouped to be evaluated together:
    ``{(material, want_gradient): [(candidate, links (3,)), ...]}``, the links of all
    checked at once; and ``[(candidate, reason)]`` for the malformed ones, the reason
    naming the field as :func:`candidate_from_msg` does."""
    by_key: dict = {}
    for m in candidates:
        by_key.setdefault((m.mass_per_length, m.radius, m.gravity, m.elbow,
                           bool(m.want_gradient)), []).append(m)
    groups: dict = {}
    bad: list = []
    for (*material, gradient), ms in by_key.items():
        try:
            group = groups.setdefault((_material(*material), gradient), [])
        except InvalidParameterError as e:
            bad.extend((m, str(e)) for m in ms)
            continue
        links = np.array([m.link_lengths for m in ms], dtype=float)
        ok = np.isfinite(links).all(axis=1) & (links > 0.0).all(axis=1)
        for m, L, good in zip(ms, links, ok.tolist()):
            if not good:
                try:
                    candidate_from_msg(m)        # raises naming the field
                except InvalidParameterError as e:
                    bad.append((m, str(e)))
                    continue
            group.append((m, L))
    return {k: v for k, v in groups.items() if v}, bad


# -- torque profiles --------------------------------------------------------------------
def _doubles(a) -> array.array:
    """A float64[] field's value: array.array takes the buffer as it is (the generated
    setters check a list or a numpy array element by element in Python)."""
    return array.array('d', np.ascontiguousarray(a, dtype=float).tobytes())


class ProfileData(NamedTuple):
    """A TorqueProfile's fields with arrays as numpy arrays, its header's stamp as
    ``stamp_ns`` [ns] (frame id empty): what the dynamics node serialises and what the
    optimiser reads back from CDR bytes."""
    run_id: str
    candidate_id: int
    path_id: str
    evaluator: str
    link_lengths: np.ndarray
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    torques: np.ndarray
    torque_jacobian: np.ndarray
    velocity_jacobian: np.ndarray
    objective: float
    feasible: bool
    reason: str
    stamp_ns: int = 0
    raw: bytes = b''              # the CDR bytes it was read from, if it was
    layout: Optional[CdrLayout] = None       # theirs (shared by the profiles alike)


_PROFILE_ARRAYS = ('times', 'positions', 'velocities', 'accelerations', 'torques',
                   'torque_jacobian', 'velocity_jacobian')
_NONE = np.zeros(0)


def profile_data(ev: Evaluation, i: int, candidate, path_id: str, evaluator: str,
                 objective_value: float, stamp_ns: int = 0) -> ProfileData:
    """The answer to ``candidate`` (a DesignCandidate or CandidateData): design ``i`` of
    ``ev``; motion and torques only if it is feasible, jacobians only if computed;
    stamped ``stamp_ns`` [ns] (the time its joint-state stream starts from)."""
    ok = bool(ev.feasible[i])
    grad = ok and ev.dtau is not None
    return ProfileData(
        candidate.run_id, int(candidate.candidate_id), path_id, evaluator,
        np.asarray(ev.links[i], dtype=float), np.asarray(ev.times, dtype=float),
        ev.q[i] if ok else _NONE, ev.qd[i] if ok else _NONE, ev.qdd[i] if ok else _NONE,
        ev.tau[i] if ok else _NONE, ev.dtau[i] if grad else _NONE,
        ev.dqd[i] if grad else _NONE, float(objective_value) if ok else 0.0, ok,
        ev.reasons[i], int(stamp_ns))


def profile_to_msg(ev: Evaluation, i: int, candidate, path_id: str,
                   evaluator: str, objective_value: float, stamp_ns: int = 0) -> TorqueProfile:
    p = profile_data(ev, i, candidate, path_id, evaluator, objective_value, stamp_ns)
    msg = TorqueProfile(run_id=p.run_id, candidate_id=p.candidate_id, path_id=p.path_id,
                        evaluator=p.evaluator, link_lengths=p.link_lengths,
                        objective=p.objective, feasible=p.feasible, reason=p.reason)
    for name in _PROFILE_ARRAYS:
        setattr(msg, name, _doubles(getattr(p, name)))
    msg.header.stamp = Time(sec=p.stamp_ns // 10 ** 9, nanosec=p.stamp_ns % 10 ** 9)
    return msg


def profile_stamp_ns(p) -> int:
    """[ns] header stamp of a TorqueProfile or ProfileData."""
    if isinstance(p, ProfileData):
        return p.stamp_ns
    return p.header.stamp.sec * 10 ** 9 + p.header.stamp.nanosec


def _write_profile(w: CdrWriter, p: ProfileData) -> dict:
    """Write ``p`` as a TorqueProfile; the byte offsets of its per-design fields."""
    at = {}
    _header(w, p.stamp_ns)
    w.string(p.run_id)
    w.u32(p.candidate_id)
    at['candidate_id'] = len(w.buf) - 4
    w.string(p.path_id)
    w.string(p.evaluator)
    w.f64_array(p.link_lengths)
    at['link_lengths'] = len(w.buf) - 24
    for name in _PROFILE_ARRAYS:
        values = getattr(p, name)
        w.f64_sequence(values)
        at[name] = len(w.buf) - 8 * np.size(values)
    w.f64(p.objective)
    at['objective'] = len(w.buf) - 8
    w.boolean(p.feasible)
    w.string(p.reason)
    return at


def profile_to_cdr(p: ProfileData) -> bytes:
    """The CDR bytes of the TorqueProfile holding ``p``."""
    w = CdrWriter()
    _write_profile(w, p)
    return w.bytes()


def profiles_to_cdr(ev: Evaluation, candidates: list, path_id: str, evaluator: str,
                    values, stamp_ns: int = 0) -> list[bytes]:
    """``profile_to_cdr(profile_data(ev, i, candidates[i], ...))`` for every design ``i``
    of ``ev``: the feasible designs of one run share one layout, so one template is
    filled for all of them at once; the others are written one by one."""
    runs: dict = {}          # run id -> its feasible designs; None -> the others
    for i, c in enumerate(candidates):
        runs.setdefault(c.run_id if ev.feasible[i] and not ev.reasons[i] else None,
                        []).append(i)
    out: list = [None] * len(candidates)
    for run_id in [r for r, idx in runs.items() if r is None or len(idx) == 1]:
        for i in runs.pop(run_id):           # no template for these
            out[i] = profile_to_cdr(profile_data(ev, i, candidates[i], path_id, evaluator,
                                                 values[i], stamp_ns))
    sources = {'positions': ev.q, 'velocities': ev.qd, 'accelerations': ev.qdd,
               'torques': ev.tau, 'torque_jacobian': ev.dtau, 'velocity_jacobian': ev.dqd}
    for idx in runs.values():
        w = CdrWriter()
        at = _write_profile(w, profile_data(ev, idx[0], candidates[idx[0]], path_id,
                                            evaluator, values[idx[0]], stamp_ns))
        names = ['candidate_id', 'link_lengths', 'objective'] + [
            n for n in sources if sources[n] is not None]
        formats = ['<u4', ('<f8', 3), '<f8'] + [('<f8', sources[n][0].size)
                                                for n in names[3:]]
        layout = np.dtype({'names': names, 'formats': formats,
                           'offsets': [at[n] for n in names], 'itemsize': len(w.buf)})
        rows = np.empty((len(idx), len(w.buf)), dtype=np.uint8)
        rows[:] = np.frombuffer(w.buf, dtype=np.uint8)
        fields = rows.view(layout)[:, 0]
        fields['candidate_id'] = [candidates[i].candidate_id for i in idx]
        fields['link_lengths'] = ev.links[idx]
        fields['objective'] = np.asarray(values, dtype=float)[idx]
        for n in names[3:]:
            fields[n] = sources[n][idx].reshape(len(idx), -1)
        for i, r in zip(idx, rows):
            out[i] = r.tobytes()
    return out


_PROFILE_VALUES = ('header.stamp.sec', 'header.stamp.nanosec', 'candidate_id',
                   'link_lengths') + _PROFILE_ARRAYS + ('objective',)
_PROFILE_LAYOUTS = LayoutCache()
_STAMP = struct.Struct('<iI')


def _read_profile(r: CdrReader) -> ProfileData:
    stamp = _read_header(r)
    return ProfileData(r.string('run_id'), r.u32('candidate_id'), r.string('path_id'),
                       r.string('evaluator'), r.f64_array(3, 'link_lengths'),
                       *(r.f64_sequence(name) for name in _PROFILE_ARRAYS),
                       r.f64('objective'), r.boolean('feasible'), r.string('reason'), stamp)


def _profile_layout(r: MarkingReader, p: ProfileData) -> CdrLayout:
    layout = CdrLayout(r, _PROFILE_VALUES, p)
    spans = [layout.at[name] for name in _PROFILE_ARRAYS]
    base = min((a for a, b in spans if b > a), default=0)
    stop = max((b for a, b in spans if b > a), default=base)
    layout.arrays = (base, (stop - base) // 8,   # the arrays: slices of one block
                     [slice((a - base) // 8, (b - base) // 8) if b > a else slice(0, 0)
                      for a, b in spans])
    return _PROFILE_LAYOUTS.add(layout)


def profile_from_cdr(data: bytes) -> ProfileData:
    """Raises :class:`~dimopt_ros.cdr.CdrError` naming the field that does not fit;
    array contents are checked by :func:`evaluation_from_profiles`. A feasible design's
    profile laid out as one read before (the same strings and sizes: the answers of one
    dynamics node to one run) is read from that layout, its arrays views of ``data``."""
    layout = _PROFILE_LAYOUTS.find(data)
    if layout is None:
        r = MarkingReader(data, 'TorqueProfile')
        p = _read_profile(r)            # raises naming the field that does not fit
        if not p.feasible:              # a reason of its own: a layout of its own
            return p._replace(raw=data)
        layout = _profile_layout(r, p)
    at, t = layout.at, layout.message
    base, count, parts = layout.arrays
    block = np.frombuffer(data, '<f8', count, base)
    sec, nsec = _STAMP.unpack_from(data, at['header.stamp.sec'][0])
    return ProfileData(t.run_id, _U32.unpack_from(data, at['candidate_id'][0])[0],
                       t.path_id, t.evaluator,
                       np.frombuffer(data, '<f8', 3, at['link_lengths'][0]),
                       *(block[part] for part in parts),
                       _F64.unpack_from(data, at['objective'][0])[0], t.feasible, t.reason,
                       sec * 10 ** 9 + nsec, data, layout)


class RunTag(NamedTuple):
    """What the optimiser needs of its own result when DDS brings it back: the run."""
    run_id: str


def run_tag_from_cdr(data: bytes, type_name: str = 'OptimizationResult') -> RunTag:
    """The run id of a message whose fields begin with a std_msgs/Header and the run id
    (OptimizationResult, OptimizationStatus), read without the rest (a result holds the
    whole history: rclpy takes milliseconds for it). Raises CdrError."""
    r = CdrReader(data, type_name)
    _read_header(r)
    return RunTag(r.string('run_id'))


def from_wire(data: bytes, msg_type):
    """A message from the bytes DDS delivered. DesignCandidate and TorqueProfile (the
    loop's high-rate types) in little endian (every x86/ARM host) are read directly into
    :class:`CandidateData` / :class:`ProfileData`; the rest by rclpy. Raises
    :class:`~dimopt_ros.cdr.CdrError` naming the field that does not fit."""
    fast = {DesignCandidate: candidate_from_cdr, TorqueProfile: profile_from_cdr}
    if msg_type in fast and data[:2] == ENCAPSULATION_LE[:2]:
        return fast[msg_type](data)
    try:
        return deserialize_message(data, msg_type)
    except Exception as e:           # noqa: BLE001 - whatever rclpy raises for bad bytes
        raise CdrError(f'{msg_type.__name__}: cannot be deserialised: {e}') from e


def infeasible_profile(candidate: DesignCandidate, path_id: str, evaluator: str,
                       reason: str) -> TorqueProfile:
    return TorqueProfile(run_id=candidate.run_id, candidate_id=candidate.candidate_id,
                         path_id=path_id, evaluator=evaluator, feasible=False,
                         link_lengths=candidate.link_lengths, reason=reason)


_PER_SAMPLE = (('q', 'positions', 3), ('qd', 'velocities', 3),
               ('qdd', 'accelerations', 3), ('tau', 'torques', 3))
_JACOBIANS = (('dtau', 'torque_jacobian', 9), ('dqd', 'velocity_jacobian', 9))


def _size(a) -> int:
    return a.size if isinstance(a, np.ndarray) else len(a)


def _flat(arrays: list) -> np.ndarray:
    """The arrays (numpy arrays of any shape, or sequences) one after another, flat (a
    view of a single numpy array)."""
    if len(arrays) == 1:
        return np.asarray(arrays[0], dtype=float).ravel()
    try:
        return np.concatenate(arrays, dtype=float) if arrays else np.zeros(0)
    except ValueError:          # not all flat
        return np.concatenate([np.ravel(a) for a in arrays], dtype=float)


def _columns(ok: list) -> Optional[dict]:
    """The arrays of profiles read from bytes of one layout (see :func:`profile_from_cdr`),
    of every profile at once: ``{field: (len(ok), values)}``; None if they are not."""
    layout = getattr(ok[0], 'layout', None) if len(ok) > 1 else None
    if layout is None or any(getattr(p, 'layout', None) is not layout for p in ok):
        return None
    rows = layout.rows([p.raw for p in ok])
    return {name: layout.column(rows, name) for name in _PROFILE_ARRAYS}


def evaluation_from_profiles(links, profiles: Iterable,
                             gradient: bool) -> Evaluation:
    """Stack D profiles (TorqueProfile or :class:`ProfileData`: answers for designs
    ``links`` D x 3, in order) into an :class:`Evaluation`, every array checked (size
    and finiteness, for all profiles at once); raises naming the bad field."""
    profiles = list(profiles)
    links = np.asarray(links, dtype=float)
    ok = [p for p in profiles if p.feasible]
    columns = _columns(ok)
    times = _flat([ok[0].times]) if ok else np.zeros(0)
    n = times.shape[0]
    if columns is not None:
        alike = (columns['times'] == times).all()
    else:
        alike = len(ok) < 2 or (all(_size(p.times) == n for p in ok) and (
            _flat([p.times for p in ok]).reshape(len(ok), n) == times).all())
    if not alike:
        raise InvalidParameterError('times', n, 'profiles of one batch must share their '
                                    'times')
    every = len(ok) == len(profiles)
    feasible = np.ones(len(profiles), dtype=bool) if every else \
        np.array([bool(p.feasible) for p in profiles], dtype=bool)
    fields = {}
    for key, name, per in _PER_SAMPLE + (_JACOBIANS if gradient else ()):
        shape = (len(ok), n, 3) if per == 3 else (len(ok), n, 3, 3)
        if columns is not None:          # one layout: one size for all
            stacked = columns[name]
            bad = stacked.shape[1] if stacked.shape[1] != n * per else None
        else:
            arrays = [getattr(p, name) for p in ok]
            bad = next((k for k in map(_size, arrays) if k != n * per), None)
            stacked = _flat(arrays) if bad is None else None
        if bad is not None:
            raise InvalidParameterError(name, bad, f'must hold {per} values per sample '
                                        f'({n * per})')
        if not np.isfinite(stacked).all():
            raise InvalidParameterError(name, 'non-finite', 'must be finite')
        if every:
            fields[key] = stacked.reshape(shape)
        else:
            fields[key] = np.zeros((len(profiles),) + shape[1:])
            fields[key][feasible] = stacked.reshape(shape)
    return Evaluation(links, times, fields['q'], fields['qd'], fields['qdd'], fields['tau'],
                      fields.get('dqd'), fields.get('dtau'), feasible,
                      tuple(p.reason for p in profiles))


def header_frame_id(cdr: bytes) -> str:
    """``header.frame_id`` of a CDR-serialised message whose first field is a
    std_msgs/Header (4-byte encapsulation, stamp sec and nanosec, then the string), read
    without deserialising the rest: a cheap filter for high-rate streams."""
    if len(cdr) < 16:
        return ''
    n = int.from_bytes(cdr[12:16], 'little' if cdr[1] else 'big')
    return cdr[16:16 + max(0, n - 1)].decode('utf-8', 'replace')


_ROW_LAYOUTS: dict = {}    # (frame id length, prefix) -> (template row, its fields)


def _joint_state_layout(frame_length: int, prefix: int) -> tuple:
    """The JointState row of a frame id of ``frame_length`` bytes after ``prefix`` free
    bytes: its constant bytes, and a structured type of the fields filled per sample."""
    key = (frame_length, prefix)
    if key not in _ROW_LAYOUTS:
        w = CdrWriter()
        _header(w, 0, 'x' * frame_length)        # stamp and frame id: filled per row
        w.u32(len(JOINT_NAMES))
        for name in JOINT_NAMES:
            w.string(name)
        offsets = []
        for _field in ('position', 'velocity', 'effort'):
            w.f64_sequence(np.zeros(3))
            offsets.append(prefix + len(w.buf) - 24)
        template = np.frombuffer(bytes(prefix) + w.bytes(), dtype=np.uint8)
        fields = np.dtype({
            'names': ['sec', 'nsec', 'frame', 'position', 'velocity', 'effort'],
            'formats': ['<i4', '<u4', ('u1', frame_length), ('<f8', 3), ('<f8', 3),
                        ('<f8', 3)],
            'offsets': [prefix + 4, prefix + 8, prefix + 16, *offsets],
            'itemsize': template.size})
        _ROW_LAYOUTS[key] = (template, fields)
    return _ROW_LAYOUTS[key]


def joint_state_rows(profile, stamp: Optional[float] = None, prefix: int = 0) -> np.ndarray:
    """The joint-state stream of a profile (TorqueProfile or ProfileData) as an N x L
    array of bytes, row k the CDR serialisation of sample k's sensor_msgs/JointState
    (position, velocity, effort = torque), stamped ``stamp`` [s] (default: the
    profile's header stamp) + the sample time, with ``header.frame_id`` =
    ``<run id>/<candidate id>``; after ``prefix`` zero bytes per row (room for a record
    header)."""
    return joint_state_block([profile], prefix, None if stamp is None else [stamp])


def joint_state_block(profiles: list, prefix: int = 0,
                      stamps: Optional[list] = None) -> np.ndarray:
    """:func:`joint_state_rows` of several profiles, one after another, filled at once:
    every sample of frame ids of one length has the same layout (one template). The
    frame ids (``<run id>/<candidate id>``) must be of one length."""
    frames = [f'{p.run_id}/{p.candidate_id}'.encode('utf-8') for p in profiles]
    if len({len(f) for f in frames}) != 1:
        raise ValueError('joint_state_block: frame ids of different lengths')
    counts = [int(np.size(p.times)) for p in profiles]
    template, layout = _joint_state_layout(len(frames[0]), prefix)
    rows = np.empty((sum(counts), template.size), dtype=np.uint8)
    rows[:] = template
    fields = rows.view(layout)[:, 0]
    fields['frame'] = np.repeat(np.frombuffer(b''.join(frames), dtype=np.uint8).reshape(
        len(frames), -1), counts, axis=0)
    starts = [profile_stamp_ns(p) * 1e-9 for p in profiles] if stamps is None else stamps
    t = np.repeat(np.asarray(starts, dtype=float), counts) + np.concatenate(
        [np.asarray(p.times, dtype=float) for p in profiles])
    sec = np.floor(t)
    fields['sec'] = sec
    fields['nsec'] = np.minimum(np.round((t - sec) * 1e9), 999_999_999)
    for field, name in (('position', 'positions'), ('velocity', 'velocities'),
                        ('effort', 'torques')):
        fields[field] = np.concatenate([np.reshape(getattr(p, name), (n, 3))
                                        for p, n in zip(profiles, counts)])
    return rows


def joint_state_cdr(profile, stamp: Optional[float] = None) -> list[bytes]:
    """:func:`joint_state_rows` as one message's bytes per sample, to publish."""
    return [r.tobytes() for r in joint_state_rows(profile, stamp)]


# -- status and result ------------------------------------------------------------------
def status_to_msg(run_id: str, state: str, iteration: int, evaluations: int,
                  best_links: Optional[np.ndarray], best_objective: float,
                  message: str = '') -> OptimizationStatus:
    return OptimizationStatus(run_id=run_id, state=state, iteration=iteration,
                              evaluations=evaluations,
                              best_links=np.zeros(3) if best_links is None else
                              np.asarray(best_links, dtype=float),
                              best_objective=float(best_objective), message=message)


def result_to_msg(run_id: str, result: Optional[SearchResult], message: str,
                  counts: dict, settings_json: str, started: float, finished: float,
                  recording: str = '', history=()) -> OptimizationResult:
    msg = OptimizationResult(run_id=run_id, message=message, settings_json=settings_json,
                             history=[EvaluatedDesign(links=r.links, feasible=r.feasible,
                                                      objective=r.objective or 0.0,
                                                      stage=r.stage) for r in history],
                             evaluators=list(counts), recording=recording,
                             evaluator_counts=[int(c) for c in counts.values()],
                             started=time_to_msg(started), finished=time_to_msg(finished))
    if result is not None:
        msg.success = True
        msg.method, msg.objective_name = result.method, result.objective_name
        msg.links = np.asarray(result.links)
        msg.ratio, msg.objective = result.ratio, result.objective
        msg.evaluations, msg.converged = result.evaluations, result.converged
        msg.gradient_norm = result.gradient_norm
        msg.far_distance, msg.near_distance = result.far_distance, result.near_distance
        msg.margin, msg.seed = result.margin, int(result.seed)
    return msg


def run_request_overrides(msg) -> dict:
    """The settings a dimopt_msgs/RunRequest sets: empty strings, a zero a1 and negative
    gravity or margin leave the optimiser's parameters as they are."""
    over = {k: v for k, v in (('method', msg.method), ('objective', msg.objective_name),
                              ('elbow', msg.elbow)) if v}
    over.update({k: v for k, v in (('gravity', msg.gravity), ('margin', msg.margin))
                 if v >= 0.0})
    if msg.a1 > 0.0:
        over['a1'] = msg.a1
    over['seed'] = msg.seed
    return over


def result_from_msg(msg: OptimizationResult) -> dict:
    """The JSON fields of ``dimopt optimize`` (plus the graph's) from a result message."""
    return {'run_id': msg.run_id, 'success': msg.success, 'message': msg.message,
            'links': [float(v) for v in msg.links], 'ratio': msg.ratio,
            'objective': msg.objective, 'objective_name': msg.objective_name,
            'evaluations': msg.evaluations, 'converged': msg.converged,
            'gradient_norm': msg.gradient_norm, 'method': msg.method,
            'far_distance': msg.far_distance, 'near_distance': msg.near_distance,
            'margin': msg.margin, 'seed': msg.seed,
            'settings': json.loads(msg.settings_json) if msg.settings_json else {},
            'evaluations_per_node': dict(zip(msg.evaluators,
                                             (int(c) for c in msg.evaluator_counts))),
            'recording': msg.recording,
            'history': [{'links': [float(v) for v in h.links],
                         'objective': h.objective if h.feasible else None,
                         'feasible': h.feasible, 'stage': h.stage} for h in msg.history]}
