"""Figures of a study or a recorded run (matplotlib, headless, PNG).

Every function writes one PNG and returns its path; every axis is labelled.
"""
from __future__ import annotations

import json
import os
from collections import defaultdict

import matplotlib
import numpy as np

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402


def _save(fig, path: str) -> str:
    """Write ``fig`` as PNG; its axes' labels go into the PNG's Description text so that
    a reader can check every axis is labelled."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.tight_layout()
    labels = [{'title': ax.get_title(), 'x': ax.get_xlabel(), 'y': ax.get_ylabel()}
              for ax in fig.axes if ax.get_label() != '<colorbar>']
    fig.savefig(path, dpi=90, metadata={'Description': json.dumps(labels),
                                        'Software': 'dimopt_ros'})
    plt.close(fig)
    return path


def polar_directions(rows, path: str) -> str:
    """Objective and a3/a2 vs path direction (as Figs 6-9), mirrored about the radial."""
    by_z = defaultdict(list)
    for r in rows:
        if r.get('study') == 'figures' and not r.get('error'):
            by_z[r['Z']].append(r)
    fig, axes = plt.subplots(1, 2, subplot_kw={'projection': 'polar'}, figsize=(10, 5))
    for z, rs in sorted(by_z.items()):
        rs = sorted(rs, key=lambda r: r['phi'])
        phi = np.radians([r['phi'] for r in rs])
        for ax, key in zip(axes, ('objective', 'ratio')):
            v = np.array([r[key] for r in rs])
            ax.plot(np.concatenate([phi, -phi[::-1]]), np.concatenate([v, v[::-1]]),
                    marker='o', label=f'Z = {z:g} m')
    for ax, title in zip(axes, ('objective U [N^2 m^2 s]', 'ratio a3/a2 [-]')):
        ax.set_title(title)
        ax.set_xlabel('path direction (0 = towards z0, 90 = circumferential)')
        ax.set_ylabel(title.split(' [')[0], labelpad=30)
        ax.legend(loc='lower left', fontsize=8)
    return _save(fig, path)


def table_heatmaps(rows, path: str) -> str:
    """Tables 1-3 as heatmaps: a3/a2 and objective over height Z and path number."""
    rs = [r for r in rows if r.get('study') == 'tables' and not r.get('error')]
    lengths = sorted({r['length'] for r in rs})
    zs = sorted({r['Z'] for r in rs})
    paths = sorted({r['path'] for r in rs})
    fig, axes = plt.subplots(len(lengths), 2, figsize=(10, 3.2 * len(lengths)), squeeze=False)
    for i, length in enumerate(lengths):
        for j, key in enumerate(('ratio', 'objective')):
            grid = np.full((len(zs), len(paths)), np.nan)
            for r in rs:
                if r['length'] == length:
                    grid[zs.index(r['Z']), paths.index(r['path'])] = r[key]
            ax = axes[i, j]
            im = ax.imshow(grid, origin='lower', aspect='auto', cmap='viridis')
            ax.set_xticks(range(len(paths)), [str(p) for p in paths])
            ax.set_yticks(range(len(zs)), [f'{z:g}' for z in zs])
            ax.set_xlabel('path number')
            ax.set_ylabel('height Z [m]')
            ax.set_title(f'{"a3/a2" if key == "ratio" else "objective U"}, path length '
                         f'{length:g} m')
            fig.colorbar(im, ax=ax)
    return _save(fig, path)


def torque_overlay(t, taus: dict, path: str) -> str:
    """tau_i(t) of several designs: ``taus`` maps a label to an (N, 3) array."""
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for label, tau in taus.items():
        for i in range(3):
            axes[i].plot(t, tau[:, i], label=label)
    for i, ax in enumerate(axes):
        ax.set_ylabel(f'tau{i + 1} [N m]')
        ax.set_xlabel('time t [s]')
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[0].set_title('joint torques of several designs')
    return _save(fig, path)


def objective_map(problem, path: str, history=(), n: int = 60) -> str:
    """U(a2, a3) over the design plane, the infeasible (reach) region shaded, and the
    designs a search evaluated drawn in order."""
    hi = problem.settings.max_reach_factor * problem.d_far * 0.75
    a = np.linspace(0.02, hi, n)
    A2, A3 = np.meshgrid(a, a, indexing='ij')
    X = np.column_stack([A2.ravel(), A3.ravel()])
    vals, _, feasible = problem.evaluate(X, False, 'map')
    U = np.where(feasible, vals, np.nan).reshape(n, n)
    fig, ax = plt.subplots(figsize=(7, 6))
    finite = U[np.isfinite(U)]
    levels = np.quantile(finite, np.linspace(0, 0.9, 25)) if finite.size else 10
    cs = ax.contourf(A2, A3, U, levels=np.unique(levels), cmap='viridis', extend='max')
    fig.colorbar(cs, ax=ax, label='objective')
    ax.contourf(A2, A3, (~feasible.reshape(n, n)).astype(float), levels=[0.5, 1.5],
                colors=['0.85'], hatches=['//'])
    pts = np.array([h.links[1:] for h in history if h.feasible]) if history else None
    if pts is not None and len(pts):
        ax.plot(pts[:, 0], pts[:, 1], '.', color='w', ms=3, alpha=0.6, label='evaluated')
        ax.plot(pts[-1, 0], pts[-1, 1], '*', color='r', ms=14, label='last')
        ax.legend(loc='upper right', fontsize=8)
    ax.set_xlabel('a2 [m]')
    ax.set_ylabel('a3 [m]')
    ax.set_title('objective map (shaded: outside the reach constraints)')
    return _save(fig, path)


def convergence(evaluations, best, path: str) -> str:
    """Best objective so far vs evaluations."""
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(evaluations, best, marker='.')
    ax.set_xlabel('evaluations')
    ax.set_ylabel('best objective so far')
    ax.set_yscale('log')
    ax.grid(alpha=0.3)
    ax.set_title('convergence')
    return _save(fig, path)
