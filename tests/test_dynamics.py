"""Physics of the core: Newton-Euler vs pinocchio.rnea (with and without a payload), IK vs
forward kinematics, rates vs finite differences, exact gradients vs central differences,
energy identities, the complex-step duals and the material's settings."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dimopt_ros.core import ad
from dimopt_ros.core.dynamics import newton_euler
from dimopt_ros.core.errors import InvalidParameterError
from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.kinematics import JointMotion, forward_kinematics
from dimopt_ros.core.objective import OBJECTIVES, objective, trapezoid_weights
from dimopt_ros.core.pinocchio_backend import build_model
from dimopt_ros.core.trajectory import PathSpec, make_path
from helpers import random_case, random_material

SETTINGS = ((0.0, 'up'), (9.81, 'down'))
CASES = [(seed, g, elbow) for seed in range(6) for g, elbow in SETTINGS]


@pytest.mark.parametrize('seed,gravity,elbow', CASES)
def test_newton_euler_equals_pinocchio_rnea(seed, gravity, elbow):
    rng = np.random.default_rng(seed)
    links, path = random_case(rng)
    mat = Material(mass_per_length=float(rng.uniform(0.5, 3.0)),
                   radius=float(rng.uniform(0.02, 0.2)), gravity=gravity, elbow=elbow)
    ours = evaluate(path, links, mat)
    ref = evaluate(path, links, mat, backend='pinocchio')
    assert ours.feasible[0] and ref.feasible[0]
    scale = np.max(np.abs(ref.tau))
    assert scale > 0
    np.testing.assert_allclose(ours.tau, ref.tau, rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize('seed,gravity,elbow', CASES)
def test_newton_euler_with_a_payload_equals_pinocchio_rnea(seed, gravity, elbow):
    rng = np.random.default_rng(50 + seed)
    links, path = random_case(rng, profile='trapezoidal' if seed % 2 else 'triangular')
    mat = random_material(rng, gravity, elbow)
    ours = evaluate(path, links, mat)
    ref = evaluate(path, links, mat, backend='pinocchio')
    bare = evaluate(path, links, Material(mass_per_length=mat.mass_per_length,
                                          radius=mat.radius, gravity=gravity, elbow=elbow))
    assert ours.feasible[0] and ref.feasible[0]
    scale = np.max(np.abs(ref.tau))
    np.testing.assert_allclose(ours.tau, ref.tau, rtol=0, atol=1e-9 * scale)
    assert np.max(np.abs(ours.tau - bare.tau)) > 1e-3 * scale     # the payload matters


def _torques(links, material, q, qd, qdd):
    """Our kernel at given joint states (a JointMotion without the IK's planar terms:
    the dynamics' own fallback) and pinocchio.rnea at the same states."""
    from dimopt_ros.core.pinocchio_backend import rnea_torques
    q, qd, qdd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, qd, qdd))
    motion = JointMotion(tuple(q.T), tuple(qd.T), tuple(qdd.T))
    ours = np.stack(newton_euler(motion, *links, material.mass_per_length, material.radius,
                                 material.gravity, material.payload_mass,
                                 material.payload_inertia), axis=-1)
    return ours, rnea_torques(material.arm(links), q, qd, qdd)


@pytest.mark.parametrize('q,qdd,joint,axis', [
    ((0.3, 0.0, 0.0), (1.0, 0.0, 0.0), 0, 2),          # stretched, horizontal: z is up
    ((0.3, 0.0, math.pi / 2), (1.0, 0.0, 0.0), 0, 0),  # link 3 vertical: x is up
    ((0.3, 0.4, -0.5), (0.0, 0.0, 1.0), 2, 1),         # joint 3 turns about y
])
def test_payload_inertia_acts_about_link_3s_axes(q, qdd, joint, axis):
    """At rest, an acceleration about one axis of the payload needs exactly that
    principal moment (x along link 3, y the joint axes, z across) and no other."""
    links = [1.0, 0.8, 0.6]
    zero = np.zeros(3)
    bare, _ = _torques(links, Material(payload_mass=1.0), q, zero, qdd)
    for k in range(3):
        moments = [0.0, 0.0, 0.0]
        moments[k] = 0.2
        ours, ref = _torques(links, Material(payload_mass=1.0, payload_inertia=moments),
                             q, zero, qdd)
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)
        assert ours[0, joint] - bare[0, joint] == pytest.approx(0.2 if k == axis else 0.0,
                                                                abs=1e-12)


def test_dynamics_fallback_equals_the_planar_terms():
    """newton_euler from q, qd, qdd alone (trigonometric) = from the IK's planar terms."""
    rng = np.random.default_rng(11)
    links, path = random_case(rng)
    mat = random_material(rng, 9.81, 'down')
    ev = evaluate(path, links, mat)
    ours, ref = _torques(links, mat, ev.q[0], ev.qd[0], ev.qdd[0])
    scale = np.abs(ev.tau).max()
    np.testing.assert_allclose(ours, ev.tau[0], rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(ref, ev.tau[0], rtol=0, atol=1e-9 * scale)


def test_pinocchio_model_is_the_papers_arm():
    model = build_model(Material(gravity=9.81).arm([1.0, 0.8, 0.6]))
    assert model.nq == 3
    assert np.isclose(sum(i.mass for i in model.inertias), 2.4)   # m_i = a_i
    assert np.allclose(model.gravity.linear, [0, 0, -9.81])


@pytest.mark.parametrize('seed', range(6))
@pytest.mark.parametrize('elbow', ['up', 'down'])
def test_inverse_kinematics_round_trips_through_forward_kinematics(seed, elbow):
    links, path = random_case(np.random.default_rng(100 + seed))
    ev = evaluate(path, links, Material(elbow=elbow))
    p = forward_kinematics(ev.q[0], links)
    np.testing.assert_allclose(p, path.positions, rtol=0, atol=1e-12)
    # the branch: elbow up has theta3 <= 0
    assert np.all(ev.q[0][:, 2] <= 0) if elbow == 'up' else np.all(ev.q[0][:, 2] >= 0)


@pytest.mark.parametrize('seed', range(4))
def test_joint_rates_match_finite_differences(seed):
    links, path = random_case(np.random.default_rng(200 + seed), samples=4001)
    ev = evaluate(path, links, Material())
    t = ev.times
    dt = t[1] - t[0]
    q, qd, qdd = ev.q[0], ev.qd[0], ev.qdd[0]
    # central differences inside each smooth phase (skip the profile's switch at T/2)
    k = np.arange(2, len(t) - 2)
    k = k[np.abs(t[k] - t[-1] / 2) > 3 * dt]
    fd_qd = (np.unwrap(q, axis=0)[k + 1] - np.unwrap(q, axis=0)[k - 1]) / (2 * dt)
    fd_qdd = (qd[k + 1] - qd[k - 1]) / (2 * dt)
    np.testing.assert_allclose(fd_qd, qd[k], atol=1e-5 * np.max(np.abs(qd)))
    np.testing.assert_allclose(fd_qdd, qdd[k], atol=1e-4 * np.max(np.abs(qdd)))


@pytest.mark.parametrize('seed', range(4))
@pytest.mark.parametrize('name', OBJECTIVES)
def test_gradient_matches_central_differences(seed, name):
    """d/da of every objective, with gravity (odd seeds), a payload (seeds 2, 3) and
    both profiles (their knots included), against central differences."""
    rng = np.random.default_rng(300 + seed)
    links, path = random_case(rng, profile='trapezoidal' if seed % 2 else 'triangular')
    g = 9.81 if seed % 2 else 0.0
    mat = random_material(rng, g, 'up' if seed < 3 else 'down', payload=seed >= 2)
    ev = evaluate(path, links, mat, gradient=True)
    _, grad = objective(name, ev.times, ev.tau, ev.qd, ev.dtau, ev.dqd)
    h = 1e-6
    fd = np.zeros(3)
    for j in range(3):
        vals = []
        for sign in (1, -1):
            L = links.copy()
            L[j] += sign * h
            e = evaluate(path, L, mat)
            vals.append(objective(name, e.times, e.tau, e.qd)[0][0])
        fd[j] = (vals[0] - vals[1]) / (2 * h)
    np.testing.assert_allclose(grad[0], fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(fd)))


def test_jacobians_match_central_differences():
    """The whole d tau / d a and d qd / d a arrays (not only an objective's gradient)."""
    rng = np.random.default_rng(17)
    links, path = random_case(rng, samples=41, profile='trapezoidal')
    mat = random_material(rng, 9.81, 'down')
    ev = evaluate(path, links, mat, gradient=True)
    h = 1e-6
    for j in range(3):
        up, down = links.copy(), links.copy()
        up[j] += h
        down[j] -= h
        e1, e0 = evaluate(path, up, mat), evaluate(path, down, mat)
        for exact, a, b in ((ev.dtau, e1.tau, e0.tau), (ev.dqd, e1.qd, e0.qd)):
            fd = (a - b) / (2 * h)
            np.testing.assert_allclose(exact[..., j], fd, rtol=0,
                                       atol=1e-6 * max(1.0, np.abs(fd).max()))
    # values with the gradient are those without it
    plain = evaluate(path, links, mat)
    for name in ('q', 'qd', 'qdd', 'tau'):
        np.testing.assert_allclose(getattr(ev, name), getattr(plain, name), rtol=1e-13,
                                   atol=1e-12)


def test_batched_evaluation_equals_one_by_one():
    links, path = random_case(np.random.default_rng(7))
    batch = np.stack([links * s for s in (1.0, 1.02, 0.98)])
    ev = evaluate(path, batch, Material(gravity=9.81), gradient=True)
    for i in range(3):
        one = evaluate(path, batch[i], Material(gravity=9.81), gradient=True)
        np.testing.assert_allclose(ev.tau[i], one.tau[0], rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(ev.dtau[i], one.dtau[0], rtol=1e-12, atol=1e-11)


@pytest.mark.parametrize('payload', [0.0, 1.5])
def test_work_done_equals_potential_energy_gained(payload):
    """Starting and ending at rest, the joints' work is the potential energy gained by
    the links and the payload (at the tool point)."""
    links = np.array([1.0, 0.9, 0.8])
    path = make_path(PathSpec((1.0, 0.3, 1.0), (0.7, 0.8, 1.6), duration=1.5, samples=20001))
    g = 9.81
    ev = evaluate(path, links, Material(gravity=g, payload_mass=payload,
                                        payload_inertia=(0.01, 0.02, 0.03)))
    power = np.sum(ev.tau[0] * ev.qd[0], axis=1)
    work = np.sum(trapezoid_weights(ev.times) * power)
    q = ev.q[0]

    def potential(k):
        th2, th23 = q[k, 1], q[k, 1] + q[k, 2]
        h2 = links[0] + 0.5 * links[1] * np.sin(th2)
        h3 = links[0] + links[1] * np.sin(th2) + 0.5 * links[2] * np.sin(th23)
        tip = links[0] + links[1] * np.sin(th2) + links[2] * np.sin(th23)
        return g * (links[1] * h2 + links[2] * h3 + payload * tip)

    gained = potential(-1) - potential(0)
    assert gained > 1.0
    assert work == pytest.approx(gained, rel=1e-4)


def test_link_one_only_spins_about_z0():
    """A vertical move in joint 1's plane needs no torque at joint 1."""
    path = make_path(PathSpec((1.2, 0.0, 0.8), (1.2, 0.0, 1.4), duration=1.0, samples=101))
    ev = evaluate(path, [1.0, 0.9, 0.8], Material(gravity=9.81))
    assert np.max(np.abs(ev.tau[0][:, 0])) < 1e-12
    assert np.max(np.abs(ev.tau[0][:, 1])) > 1.0


def test_complex_step_duals_are_exact():
    """ad: values and derivatives of a rational function with a square root, through
    seed / primal / jacobian, equal the analytic ones to rounding (no step error)."""
    links = np.array([[1.3, 0.7, 0.4], [0.9, 1.1, 2.0]])
    a1, a2, a3 = ad.seed(links)
    x = np.linspace(0.5, 2.0, 7)                       # a path constant (N,)
    f = (a2 * a2 * a3 / a1 + ad.sqrt(a2 + a3 * a3 * x) - 1.0 / (a1 + x)) * x
    v = ad.primal(f)
    A1, A2, A3 = (links[:, j:j + 1] for j in range(3))
    root = np.sqrt(A2 + A3 * A3 * x)
    np.testing.assert_allclose(v, (A2 * A2 * A3 / A1 + root - 1.0 / (A1 + x)) * x, rtol=1e-15)
    jac = ad.jacobian([f, x], 2, 7)                     # (D, N, 2, 3)
    exact = np.stack([(-A2 * A2 * A3 / A1 ** 2 + 1.0 / (A1 + x) ** 2) * x,
                      (2 * A2 * A3 / A1 + 0.5 / root) * x,
                      (A2 * A2 / A1 + A3 * x / root) * x], axis=-1)
    np.testing.assert_allclose(jac[:, :, 0, :], exact, rtol=1e-14)
    assert np.all(jac[:, :, 1, :] == 0.0)               # a constant has no derivative
    neg = ad.sqrt(a2 + 0.0 * x, sign=-1.0)
    np.testing.assert_allclose(ad.primal(neg), -np.sqrt(A2 + 0 * x), rtol=1e-15)
    np.testing.assert_allclose(ad.jacobian([neg], 2, 7)[:, :, 0, 1], -0.5 / np.sqrt(A2) +
                               0 * x, rtol=1e-15)
    c = ad.clip(a2 * 1.0 + 0.0 * x, 0.0, 1.0)            # clips the value, keeps d/da
    assert np.all(ad.primal(c) <= 1.0) and ad.primal(c)[0, 0] == 0.7
    assert np.all(ad.jacobian([c], 2, 7)[:, :, 0, 1] == 1.0)


@pytest.mark.parametrize('kwargs,field', [
    (dict(mass_per_length=0.0), 'mass_per_length'),
    (dict(mass_per_length=2e9), 'mass_per_length'),
    (dict(radius=-0.1), 'radius'),
    (dict(radius=math.nan), 'radius'),
    (dict(gravity=-9.81), 'gravity'),
    (dict(gravity=2e3), 'gravity'),
    (dict(elbow='sideways'), 'elbow'),
    (dict(payload_mass=-1.0), 'payload_mass'),
    (dict(payload_mass=math.inf), 'payload_mass'),
    (dict(payload_inertia=(0.1, -0.1, 0.1)), 'payload_inertia[1]'),
    (dict(payload_inertia=(0.1, 0.1)), 'payload_inertia'),
    (dict(payload_inertia=0.1), 'payload_inertia'),
])
def test_bad_material_names_the_field(kwargs, field):
    with pytest.raises(InvalidParameterError) as e:
        Material(**kwargs)
    assert e.value.field == field


def test_material_settings_normalise():
    m = Material(mass_per_length=2, gravity=9, payload_mass=1, payload_inertia=[0, 1, 2])
    assert m.payload_inertia == (0.0, 1.0, 2.0) and isinstance(m.mass_per_length, float)
    arm = m.arm([1, 1, 1])
    assert arm.payload_mass == 1.0 and arm.payload_inertia == (0.0, 1.0, 2.0)
    model = build_model(arm)
    assert np.isclose(sum(i.mass for i in model.inertias), 3 * 2.0 + 1.0)
