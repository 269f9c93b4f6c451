"""One self-contained HTML report from the demo's stage results: figures embedded as base64 PNG or GIF (animated),
tables with a sentence per column, and every table also written as JSON (``tables/NAME.json``)."""

from __future__ import annotations

import base64
import html
import json

_CSS = """body{font-family:system-ui,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.6em 0;font-size:.85em}td,th{border:1px solid #ccc;padding:.25em .5em;
text-align:right}th{background:#f3f3f3}td:first-child,td:nth-child(2){text-align:left}
caption{caption-side:top;text-align:left;font-size:.95em;padding:.3em 0}img{max-width:100%}
.note{background:#fff8e0;border-left:4px solid #e0b000;padding:.5em 1em}dl{font-size:.85em}dt{font-weight:600}"""


def _cell(v):
    if isinstance(v, bool) or v is None:
        return "–" if v is None else ("yes" if v else "no")
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return ", ".join(_cell(x) for x in v)
    return html.escape(str(v))


def _table(name, t) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in t.columns)
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>" for row in t.rows)
    meaning = "".join(f"<dt>{html.escape(str(k))}</dt><dd>{html.escape(v)}</dd>" for k, v in t.meaning.items())
    return (f"<table><caption>{html.escape(t.caption)} <small>(JSON: <code>tables/{name}.json</code>)</small>"
            f"</caption><tr>{head}</tr>{body}</table><dl>{meaning}</dl>")


def write_tables(out, results):
    (out / "tables").mkdir(exist_ok=True)
    for res in results.values():
        for name, t in res.tables.items():
            (out / "tables" / f"{name}.json").write_text(json.dumps(
                {"caption": t.caption, "columns": t.columns, "rows": t.rows, "meaning": t.meaning}, indent=1))


def write_report(out, title, intro, results, not_yet, footer) -> None:
    """``results``: stage name -> StageResult; ``not_yet``: name -> sentence for stages this version lacks."""
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>", intro]
    for name, res in results.items():
        parts.append(f"<h2 id='{name}'>{html.escape(res.title)}</h2><p>{html.escape(res.summary)}</p>")
        parts += [_table(n, t) for n, t in res.tables.items()]
        for fname, caption in res.figures.items():
            b64 = base64.b64encode((out / fname).read_bytes()).decode()
            mime = "image/gif" if str(fname).lower().endswith(".gif") else "image/png"
            parts.append(f"<figure><img alt='{html.escape(fname)}' src='data:{mime};base64,{b64}'>"
                         f"<figcaption>{html.escape(caption)} <small>({html.escape(fname)})</small></figcaption>"
                         f"</figure>")
    for name, text in not_yet.items():
        parts.append(f"<h2 id='{name}'>{html.escape(name.capitalize())}</h2><p class='note'>{html.escape(text)}</p>")
    parts.append(footer + "</body></html>")
    (out / "report.html").write_text("\n".join(parts))
