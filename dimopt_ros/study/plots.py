"""Figures of a study or a recorded run (matplotlib, headless, PNG).

Every function writes one PNG and returns its path; every axis is labelled.
"""
from __future__ import annotations

import json
import os
from collections import defaultdict

import matplotlib
import numpy as np

from ..core.kinematics import joint_positions

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402


def _save(fig, path: str) -> str:
    """Write ``fig`` as PNG; its axes' labels go into the PNG's Description text so that
    a reader can check every axis is labelled. An axis without both labels is an error
    (ValueError), not a figure."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.tight_layout()
    labels = [{'title': ax.get_title(), 'x': ax.get_xlabel(), 'y': ax.get_ylabel()}
              for ax in fig.axes if ax.get_label() != '<colorbar>']
    bare = [a for a in labels if not (a['x'] and a['y'])]
    if bare:
        plt.close(fig)
        raise ValueError(f'{path}: axes without a label: {bare}')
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


OBJECTIVE_LABELS = {'effort': 'U = int |tau|^2 dt [N^2 m^2 s]', 'peak': 'peak |tau| [N m]',
                    'rms': 'rms torque [N m]', 'energy': 'energy int |tau qd| dt [J]'}


def objective_label(name: str) -> str:
    return OBJECTIVE_LABELS.get(name, f'objective {name}')


def task_sweep(rows, keys, units: dict, objective_name: str, path: str) -> str:
    """The optimum (a2, a3 and the objective) against each swept value: one row of axes
    per key, one line per combination of the other keys' values."""
    rs = [r for r in rows if r.get('study') == 'task' and not r.get('error')]
    keys = list(keys)
    fig, axes = plt.subplots(max(1, len(keys)), 3, figsize=(12, 3.3 * max(1, len(keys))),
                             squeeze=False)
    quantities = (('a2', 'a2 [m]'), ('a3', 'a3 [m]'),
                  ('objective', objective_label(objective_name)))
    for i, key in enumerate(keys):
        others = [k for k in keys if k != key]
        series = defaultdict(list)
        for r in rs:
            series[tuple(r.get(k) for k in others)].append(r)
        for j, (q, label) in enumerate(quantities):
            ax = axes[i, j]
            for combo, group in sorted(series.items(), key=lambda kv: str(kv[0])):
                group = sorted(group, key=lambda r: r[key])
                name = ', '.join(f'{k} = {v:g}' for k, v in zip(others, combo)) or 'optimum'
                ax.plot([r[key] for r in group], [r[q] for r in group], marker='o',
                        label=name)
            ax.set_xlabel(f'{key} [{units.get(key, "-")}]')
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            ax.set_title(f'optimal {q} vs {key}')
            if j == 0 and len(series) > 1:
                ax.legend(fontsize=7)
    return _save(fig, path)


def pareto(front: dict, path: str) -> str:
    """The front of the objective against the mass of links 2 and 3, and the designs
    along it (a2, a3 against the mass)."""
    pts = [p for p in front['points'] if not p['error']]
    mass = np.array([p['mass'] for p in pts])
    obj = np.array([p['objective'] for p in pts])
    conv = np.array([p['converged'] for p in pts], dtype=bool)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.8))
    ax.plot(mass, obj, '-', color='0.6')
    ax.plot(mass[conv], obj[conv], 'o', color='tab:blue', label='converged optimum')
    if (~conv).any():
        ax.plot(mass[~conv], obj[~conv], 'x', color='tab:red', ms=10, label='not converged')
    free = front['unconstrained']
    if not free['error']:
        ax.plot([free['mass']], [free['objective']], '*', color='tab:orange', ms=16,
                label='unconstrained optimum')
    limit = front['reach_limit'] * front['mass_per_length']
    ax.axvline(limit, color='tab:red', ls=':', label='reach limit (a2 + a3 = d_far)')
    ax.set_xlabel('mass of links 2 and 3, rho (a2 + a3) [kg]')
    ax.set_ylabel(objective_label(front['objective_name']))
    ax.set_title('trade-off: objective vs mass (each point an optimum with a2 + a3 <= s_k)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    bx.plot(mass, [p['a2'] for p in pts], 'o-', label='a2')
    bx.plot(mass, [p['a3'] for p in pts], 's-', label='a3')
    bx.set_xlabel('mass of links 2 and 3, rho (a2 + a3) [kg]')
    bx.set_ylabel('link length [m]')
    bx.set_title('the optimal designs along the front')
    bx.grid(alpha=0.3)
    bx.legend(fontsize=8)
    return _save(fig, path)


arm_points = joint_positions    # [m] base, joint 2, joint 3 and the tool point of the arm


def arm_snapshots(links, times, q, positions, path: str, title: str = '') -> str:
    """The arm at the instants ``times`` (rows of ``q``): a side view in joint 1's plane
    (radial distance from z0 against height: links 2 and 3 as they bend) and a top view,
    with the path."""
    pts = arm_points(links, q)                            # (K, 4, 3)
    positions = np.asarray(positions, dtype=float)
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, len(times)))
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5.2))
    q1 = np.asarray(q, dtype=float)[:, 0]
    for k, t in enumerate(times):
        p = pts[k]
        # side view: the coordinate along joint 1's direction (u1 = (cos q1, sin q1, 0))
        u = p[:, 0] * np.cos(q1[k]) + p[:, 1] * np.sin(q1[k])
        ax.plot(u[1:], p[1:, 2], '-o', color=colours[k], lw=3, ms=5, label=f't = {t:.3g} s')
        bx.plot(p[1:, 0], p[1:, 1], '-o', color=colours[k], lw=3, ms=5, label=f't = {t:.3g} s')
    ax.plot([0.0, 0.0], [0.0, float(links[0])], '-', color='0.4', lw=5, label='link 1')
    r = np.hypot(positions[:, 0], positions[:, 1])
    ax.plot(r, positions[:, 2], '--', color='k', lw=1, label='path')
    bx.plot(positions[:, 0], positions[:, 1], '--', color='k', lw=1, label='path')
    bx.plot([0.0], [0.0], 's', color='0.4', ms=8, label='z0 axis')
    ax.set_xlabel('distance from the z0 axis in joint 1\'s plane [m]')
    ax.set_ylabel('height z [m]')
    ax.set_title('side view (links 2 and 3 in joint 1\'s plane)')
    bx.set_xlabel('x [m]')
    bx.set_ylabel('y [m]')
    bx.set_title('top view')
    for a in (ax, bx):
        a.set_aspect('equal', adjustable='datalim')
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc='best')
    if title:
        fig.suptitle(title)
    return _save(fig, path)
