"""Verdicts on the paper's three conclusions, from the rows of a figures sweep.

Each verdict carries the numbers behind it and whether our results agree; correct physics
that disagrees with the paper is reported as a disagreement, never tuned away.
"""
from __future__ import annotations

from collections import defaultdict


def _figures(rows):
    by_z = defaultdict(dict)
    for r in rows:
        if r.get('study') == 'figures' and not r.get('error'):
            by_z[r['Z']][r['phi']] = r
    return by_z


def conclusion_1(rows) -> dict:
    """Links nearly stretched at the farthest point: (a2 + a3) / d_far in the plane of
    joint 2 (Z = a1), without gravity; the paper says 2-3 % beyond d_far."""
    plane = [r for r in rows if r.get('study') == 'figures' and not r.get('error')
             and abs(r['Z'] - r['a1']) < 1e-9]
    s = [r['stretch'] for r in plane]
    if not s:
        return {'claim': 1, 'agrees': None, 'text': 'no case in the plane of joint 2'}
    agrees = all(1.0 < v < 1.10 for v in s)
    return {'claim': 1, 'agrees': agrees, 'cases': len(s), 'min': min(s), 'max': max(s),
            'text': f'(a2 + a3) / d_far over {len(s)} paths in the plane of joint 2: '
                    f'{min(s):.4f} .. {max(s):.4f} ({(min(s) - 1) * 100:.1f} % .. '
                    f'{(max(s) - 1) * 100:.1f} % beyond the farthest point; the paper says '
                    f'about 2-3 %). Nearly stretched at the far end: '
                    f'{"yes" if agrees else "no"}.'}


def conclusion_2(rows) -> dict:
    """a3/a2 larger for directions between circumferential and radial than for either."""
    out = []
    agrees = True
    for z, by_phi in sorted(_figures(rows).items()):
        if not {0, 90, 180} <= set(by_phi):
            continue
        ratio = {phi: r['ratio'] for phi, r in by_phi.items()}
        inner = [ratio[p] for p in ratio if 0 < p < 90]
        outer = [ratio[p] for p in ratio if 90 < p < 180]
        ok_in = bool(inner) and max(inner) > max(ratio[0], ratio[90])
        ok_out = bool(outer) and max(outer) > max(ratio[90], ratio[180])
        agrees = agrees and ok_in and ok_out
        out.append(f'Z = {z:g}: a3/a2 radial-in {ratio[0]:.3f}, circumferential '
                   f'{ratio[90]:.3f}, radial-out {ratio[180]:.3f}; between them up to '
                   f'{max(inner):.3f} (in-side, {"larger" if ok_in else "not larger"}) and '
                   f'{max(outer):.3f} (out-side, {"larger" if ok_out else "not larger"})')
    if not out:
        return {'claim': 2, 'agrees': None, 'text': 'no complete direction fan in the sweep'}
    return {'claim': 2, 'agrees': agrees, 'text': '; '.join(out) + '.'}


def conclusion_3(rows) -> dict:
    """Radial motion costs less than circumferential motion (same start, same length)."""
    out, inward, outward = [], True, True
    for z, by_phi in sorted(_figures(rows).items()):
        if not {0, 90, 180} <= set(by_phi):
            continue
        u = {phi: by_phi[phi]['objective'] for phi in (0, 90, 180)}
        inward = inward and u[0] < u[90]
        outward = outward and u[180] < u[90]
        out.append(f'Z = {z:g}: U radial-in {u[0]:.4g}, circumferential {u[90]:.4g}, '
                   f'radial-out {u[180]:.4g}')
    if not out:
        return {'claim': 3, 'agrees': None, 'text': 'no complete direction fan in the sweep'}
    towards = 'cheaper' if inward else 'not cheaper'
    away = 'cheaper' if outward else 'dearer (it needs longer links)'
    text = '; '.join(out) + (f'. Radial motion towards z0 is {towards} than circumferential '
                             f'at every height; away from z0 it is {away}.')
    return {'claim': 3, 'agrees': inward, 'towards_axis': inward, 'away_from_axis': outward,
            'text': text}


def verdicts(rows) -> list[dict]:
    return [conclusion_1(rows), conclusion_2(rows), conclusion_3(rows)]


def format_verdicts(vs) -> str:
    names = {1: 'Conclusion 1 (links nearly stretched at the farthest point)',
             2: 'Conclusion 2 (a3/a2 largest between circumferential and radial)',
             3: 'Conclusion 3 (radial motion cheaper than circumferential)'}
    lines = []
    for v in vs:
        word = {True: 'AGREES', False: 'DISAGREES', None: 'NOT TESTED'}[v['agrees']]
        lines.append(f'{names[v["claim"]]}: {word}\n  {v["text"]}')
    return '\n'.join(lines)
