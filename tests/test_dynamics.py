"""Physics of the core: Newton-Euler vs pinocchio.rnea, IK vs forward kinematics, rates vs
finite differences, exact gradients vs central differences, and an energy identity."""
from __future__ import annotations

import numpy as np
import pytest

from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.kinematics import forward_kinematics
from dimopt_ros.core.objective import OBJECTIVES, objective, trapezoid_weights
from dimopt_ros.core.pinocchio_backend import build_model
from dimopt_ros.core.trajectory import PathSpec, make_path
from helpers import random_case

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
    links, path = random_case(np.random.default_rng(300 + seed))
    mat = Material(gravity=9.81 if seed % 2 else 0.0)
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


def test_batched_evaluation_equals_one_by_one():
    links, path = random_case(np.random.default_rng(7))
    batch = np.stack([links * s for s in (1.0, 1.02, 0.98)])
    ev = evaluate(path, batch, Material(gravity=9.81), gradient=True)
    for i in range(3):
        one = evaluate(path, batch[i], Material(gravity=9.81), gradient=True)
        np.testing.assert_allclose(ev.tau[i], one.tau[0], rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(ev.dtau[i], one.dtau[0], rtol=1e-12, atol=1e-11)


def test_work_done_equals_potential_energy_gained():
    """Starting and ending at rest, the joints' work is the links' potential energy gain."""
    links = np.array([1.0, 0.9, 0.8])
    path = make_path(PathSpec((1.0, 0.3, 1.0), (0.7, 0.8, 1.6), duration=1.5, samples=20001))
    g = 9.81
    ev = evaluate(path, links, Material(gravity=g))
    power = np.sum(ev.tau[0] * ev.qd[0], axis=1)
    work = np.sum(trapezoid_weights(ev.times) * power)
    q = ev.q[0]

    def potential(k):
        th2, th23 = q[k, 1], q[k, 1] + q[k, 2]
        h2 = links[0] + 0.5 * links[1] * np.sin(th2)
        h3 = links[0] + links[1] * np.sin(th2) + 0.5 * links[2] * np.sin(th23)
        return g * (links[1] * h2 + links[2] * h3)

    gained = potential(-1) - potential(0)
    assert gained > 1.0
    assert work == pytest.approx(gained, rel=1e-4)


def test_link_one_only_spins_about_z0():
    """A vertical move in joint 1's plane needs no torque at joint 1."""
    path = make_path(PathSpec((1.2, 0.0, 0.8), (1.2, 0.0, 1.4), duration=1.0, samples=101))
    ev = evaluate(path, [1.0, 0.9, 0.8], Material(gravity=9.81))
    assert np.max(np.abs(ev.tau[0][:, 0])) < 1e-12
    assert np.max(np.abs(ev.tau[0][:, 1])) > 1.0
