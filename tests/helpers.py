"""Seeded random arms, materials and reachable paths for the physics tests."""
from __future__ import annotations

import numpy as np

from dimopt_ros.core.evaluate import Material
from dimopt_ros.core.kinematics import reach_violations
from dimopt_ros.core.trajectory import PathSpec, make_path


def random_case(rng: np.random.Generator, samples: int = 201, margin: float = 0.05,
                profile: str = 'triangular'):
    """``(links (3,), path)``: a random arm and a random straight path it can follow
    (a trapezoidal profile cruises for 20 to 60 % of its duration)."""
    while True:
        links = rng.uniform([0.3, 0.4, 0.3], [2.0, 1.5, 1.5])
        reach = links[1] + links[2]
        pts = []
        for _ in range(2):
            d = rng.uniform(abs(links[1] - links[2]) + 0.15 * reach, 0.85 * reach)
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            pts.append(np.array([0.0, 0.0, links[0]]) + d * direction)
        T = float(rng.uniform(0.5, 3.0))
        if profile == 'triangular':
            spec = PathSpec(tuple(pts[0]), tuple(pts[1]), duration=T, samples=samples)
        else:   # accelerate for a fraction f of T: v = L / ((1 - f) T), A = v / (f T)
            f = float(rng.uniform(0.2, 0.4))
            L = float(np.linalg.norm(pts[1] - pts[0]))
            v = L / ((1.0 - f) * T)
            spec = PathSpec(tuple(pts[0]), tuple(pts[1]), peak_speed=v,
                            acceleration=v / (f * T), samples=samples, profile=profile)
        path = make_path(spec)
        r = np.hypot(path.positions[:, 0], path.positions[:, 1])
        if r.min() < 0.05 or spec.length < 0.1:
            continue
        ok, _ = reach_violations(path, links[None, :], margin)
        if ok[0]:
            return links, path


def random_material(rng: np.random.Generator, gravity: float = 0.0, elbow: str = 'up',
                    payload: bool = True) -> Material:
    """Random link material and, with ``payload``, a random payload (mass and inertia)."""
    extra = {}
    if payload:
        extra = dict(payload_mass=float(rng.uniform(0.1, 3.0)),
                     payload_inertia=tuple(float(x) for x in rng.uniform(0.0, 0.05, 3)))
    return Material(mass_per_length=float(rng.uniform(0.5, 3.0)),
                    radius=float(rng.uniform(0.02, 0.2)), gravity=gravity, elbow=elbow,
                    **extra)
