"""Seeded random arms and reachable paths for the physics tests."""
from __future__ import annotations

import numpy as np

from dimopt_ros.core.kinematics import reach_violations
from dimopt_ros.core.trajectory import PathSpec, make_path


def random_case(rng: np.random.Generator, samples: int = 201, margin: float = 0.05):
    """``(links (3,), path)``: a random arm and a random straight path it can follow."""
    while True:
        links = rng.uniform([0.3, 0.4, 0.3], [2.0, 1.5, 1.5])
        reach = links[1] + links[2]
        pts = []
        for _ in range(2):
            d = rng.uniform(abs(links[1] - links[2]) + 0.15 * reach, 0.85 * reach)
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            pts.append(np.array([0.0, 0.0, links[0]]) + d * direction)
        spec = PathSpec(tuple(pts[0]), tuple(pts[1]), duration=float(rng.uniform(0.5, 3.0)),
                        samples=samples)
        path = make_path(spec)
        r = np.hypot(path.positions[:, 0], path.positions[:, 1])
        if r.min() < 0.05 or spec.length < 0.1:
            continue
        ok, _ = reach_violations(path, links[None, :], margin)
        if ok[0]:
            return links, path
