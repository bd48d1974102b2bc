"""One self-contained HTML report (figures embedded) for a sweep or a recorded run."""
from __future__ import annotations

import base64
import html
import json
import os
from typing import Optional, Sequence


def _img(path: str) -> str:
    with open(path, 'rb') as f:
        data = base64.b64encode(f.read()).decode('ascii')
    return (f'<figure><img alt="{html.escape(os.path.basename(path))}" '
            f'src="data:image/png;base64,{data}"><figcaption>'
            f'{html.escape(os.path.basename(path))}</figcaption></figure>')


def _table(rows: list[dict], columns: list[str]) -> str:
    head = ''.join(f'<th>{html.escape(c)}</th>' for c in columns)
    body = []
    for r in rows:
        cells = []
        for c in columns:
            v = r.get(c, '')
            cells.append(f'<td>{v:.6g}</td>' if isinstance(v, float) else
                         f'<td>{html.escape(str(v))}</td>')
        body.append('<tr>' + ''.join(cells) + '</tr>')
    return f'<table><tr>{head}</tr>{"".join(body)}</table>'


def write_report(path: str, title: str, settings: dict, figures: list[str],
                 rows: Sequence[dict] = (), columns: Sequence[str] = (), verdicts=(),
                 summary: Optional[dict] = None) -> str:
    parts = [f'<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}'
             '</title><style>body{font-family:sans-serif;max-width:1100px;margin:auto}'
             'table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;'
             'padding:2px 6px}img{max-width:100%}</style></head><body>',
             f'<h1>{html.escape(title)}</h1>',
             '<h2>Settings and assumptions</h2>',
             f'<pre>{html.escape(json.dumps(settings, indent=1))}</pre>']
    if verdicts:
        parts.append('<h2>The paper\'s conclusions</h2><ul>')
        for v in verdicts:
            word = {True: 'agrees', False: 'disagrees', None: 'not tested'}[v['agrees']]
            parts.append(f'<li><b>Conclusion {v["claim"]}: {word}.</b> '
                         f'{html.escape(v["text"])}</li>')
        parts.append('</ul>')
    if summary:
        parts.append('<h2>Summary</h2>'
                     f'<pre>{html.escape(json.dumps(summary, indent=1, default=str))}</pre>')
    if rows:
        parts.append('<h2>Results</h2>' + _table(list(rows), list(columns)))
    parts.append('<h2>Figures</h2>' + ''.join(_img(f) for f in figures))
    parts.append('</body></html>')
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, 'w', encoding='utf-8') as f:
        f.write('\n'.join(parts))
    return path
