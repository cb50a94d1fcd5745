"""A self-contained HTML page of titled fragments, with plotly.js embedded once: it opens offline.

Fragments hold HTML made by the helpers here, which escape every text they are given;
:func:`figure` places a plot whose data travels as JSON beside it, drawn by the page's one
script when it loads.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import UTC, datetime
from html import escape

from plotly.offline import get_plotlyjs

import loadsim
from loadsim.jsonsafe import finite_or_none

__all__ = ["Fragment", "figure", "json_block", "paragraph", "plot_layout", "render_page", "table"]


@dataclass(frozen=True)
class Fragment:
    """One section of a page: a heading (``level`` 2 for ``<h2>``, 3 for ``<h3>``...) and its HTML."""

    title: str
    html: str
    level: int = 2


def _script_json(value) -> str:
    """JSON safe inside a ``<script>`` element (no ``<``, ``>`` or ``&`` left to end it)."""
    text = json.dumps(finite_or_none(value), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def plot_layout(x_title: str, y_title: str, **extra) -> dict:
    """A plot's layout: titled axes and a legend under the plot; ``extra`` adds or replaces keys."""
    return {
        "margin": {"l": 70, "r": 20, "t": 30, "b": 60},
        "xaxis": {"title": {"text": x_title}},
        "yaxis": {"title": {"text": y_title}},
        "legend": {"orientation": "h", "y": -0.25},
        **extra,
    }


def figure(figure_id: str, traces: list[dict], layout: dict, height_px: int | None = None) -> str:
    """A plot: a placeholder ``<div>`` (``height_px`` tall, else the page's default) and its plotly
    figure (``traces``, ``layout``) as JSON; NaN become gaps."""
    spec = _script_json({"data": traces, "layout": layout})
    name = escape(figure_id)
    style = "" if height_px is None else f' style="height: {int(height_px)}px"'
    return f'<div class="figure" id="{name}"{style}></div>\n<script type="application/json" data-figure-for="{name}">{spec}</script>'


def paragraph(text: str) -> str:
    return f"<p>{escape(text)}</p>"


def _cell(value) -> str:
    if isinstance(value, float):
        return escape(f"{value:.6g}")
    if isinstance(value, (dict, list)):
        return f"<code>{escape(json.dumps(finite_or_none(value), sort_keys=True))}</code>"
    return escape("" if value is None else str(value))


def table(rows: list[tuple], header: tuple[str, ...] | None = None) -> str:
    """A table of rows of values (floats to 6 significant digits, dicts and lists as JSON)."""
    head = "" if header is None else "<thead><tr>" + "".join(f"<th>{escape(h)}</th>" for h in header) + "</tr></thead>"
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>" for row in rows)
    return f"<table>{head}<tbody>{body}</tbody></table>"


def json_block(value, summary: str) -> str:
    """A collapsed block of pretty JSON."""
    text = json.dumps(finite_or_none(value), indent=2, sort_keys=True)
    return f"<details><summary>{escape(summary)}</summary><pre>{escape(text)}</pre></details>"


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 0 auto; max-width: 1100px; padding: 1rem 2rem; color: #222; }
h1 { font-size: 1.5rem; } h2 { font-size: 1.2rem; border-bottom: 1px solid #ccc; margin-top: 2rem; } h3 { font-size: 1.05rem; }
table { border-collapse: collapse; margin: 0.5rem 0; } td, th { border: 1px solid #ddd; padding: 0.2rem 0.6rem; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } code, pre { font-size: 0.85rem; white-space: pre-wrap; word-break: break-word; }
.figure { width: 100%; height: 380px; } .generated { color: #666; font-size: 0.85rem; }
"""

_DRAW = """
for (const spec of document.querySelectorAll("script[data-figure-for]")) {
  const figure = JSON.parse(spec.textContent);
  Plotly.newPlot(document.getElementById(spec.dataset.figureFor), figure.data, figure.layout, { displaylogo: false, responsive: true });
}
"""


def render_page(title: str, fragments: list[Fragment], generated_at: datetime | None = None) -> str:
    """The whole page: the title, the fragments in order, plotly.js once, and the script that draws the figures."""
    generated_at = generated_at or datetime.now(UTC)
    sections = "\n".join(f"<section><h{f.level}>{escape(f.title)}</h{f.level}>\n{f.html}\n</section>" for f in fragments)
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{escape(title)}</title>
<style>{_STYLE}</style>
<script>{get_plotlyjs()}</script>
</head>
<body>
<h1>{escape(title)}</h1>
<p class="generated">Generated {escape(generated_at.isoformat(timespec="seconds"))} by loadsim {escape(loadsim.__version__)}.</p>
{sections}
<script>{_DRAW}</script>
</body>
</html>
"""
