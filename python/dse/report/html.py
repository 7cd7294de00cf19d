"""The report as one self-contained HTML page (issue 15): the Markdown report that
:func:`dse.report.synthetic.write_report` and :func:`dse.report.real.write_real_report` write,
rendered with its tables and with every figure (PNG, GIF) embedded as a data URI, so the page
opens in a browser from anywhere (mailed, copied off a test vehicle) without its files."""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

from markdown_it import MarkdownIt
from plotly.offline import get_plotlyjs

__all__ = [
    "write_html_page",
]

_MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".svg": "image/svg+xml"}
_IMG = re.compile(r'<img src="([^"]+)"')

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 72rem; margin: 2rem auto; padding: 0 1rem;
       color: #1b1b1b; line-height: 1.45; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 0.9rem; }
th, td { border: 1px solid #c8c8c8; padding: 0.25rem 0.6rem; text-align: right; }
th { background: #eef1f5; } td:first-child, th:first-child { text-align: left; }
tr:nth-child(even) td { background: #f8f9fb; }
img { max-width: 100%; height: auto; }
code { background: #f1f1f1; padding: 0 0.2rem; border-radius: 3px; }
h1, h2, h3 { border-bottom: 1px solid #e2e2e2; padding-bottom: 0.2rem; }
"""


_MARK = re.compile(r"<!--dse-interactive:([^>]+?)-->(.*?</p>)", re.S)


def _embed(
    match: re.Match[str], base: Path, missing: list[str], interactive: dict[str, str]
) -> str:
    src = html.unescape(match.group(1))
    mark = f"<!--dse-interactive:{Path(src).name}-->" if Path(src).name in interactive else ""
    if src.startswith(("data:", "http://", "https://")):
        return match.group(0)
    path = base / src
    mime = _MIME.get(path.suffix.lower())
    if mime is None or not path.is_file():
        missing.append(src)
        return match.group(0)
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'{mark}<img src="data:{mime};base64,{data}"'


def _plotly_js() -> str:
    """plotly.js itself (about 4.7 MB), inlined so the page needs no network."""
    js: str = get_plotlyjs()
    return js


def write_html_page(
    md_path: str | Path,
    out: str | Path | None = None,
    interactive: dict[str, str] | None = None,
) -> Path:
    """Renders the Markdown file ``md_path`` into ``out`` (default: beside it, ``.html``) with its
    figures embedded; returns the page. ``interactive`` maps a figure's file name to an HTML
    fragment (:mod:`dse.viz.interactive`) placed right after that figure, with plotly.js once in
    the page. Raises FileNotFoundError naming every figure the report refers to that is not on
    disk (a page with holes would pass for a whole one), and ValueError naming an interactive
    figure whose static figure the report does not show."""
    interactive = {k: v for k, v in (interactive or {}).items() if v}
    md_path = Path(md_path)
    out = Path(out) if out is not None else md_path.with_suffix(".html")
    text = md_path.read_text(encoding="utf-8")
    body = MarkdownIt("commonmark", {"html": False}).enable("table").render(text)
    missing: list[str] = []
    body = _IMG.sub(lambda m: _embed(m, md_path.parent, missing, interactive), body)
    if missing:
        raise FileNotFoundError(
            f"{md_path}: {len(missing)} figure(s) not found beside the report: "
            + ", ".join(missing[:5])
        )
    placed: set[str] = set()

    def place(m: re.Match[str]) -> str:
        placed.add(m.group(1))
        return f'{m.group(2)}\n<div class="interactive">{interactive[m.group(1)]}</div>'

    body = _MARK.sub(place, body)
    if set(interactive) - placed:
        raise ValueError(
            f"{md_path}: interactive figure(s) {sorted(set(interactive) - placed)} have no "
            "figure of that name in the report"
        )
    script = f"<script>{_plotly_js()}</script>\n" if interactive else ""
    title = next((line[2:].strip() for line in text.splitlines() if line.startswith("# ")), "dse")
    page = (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_STYLE}</style>\n{script}</head>\n"
        f"<body>\n{body}</body>\n</html>\n"
    )
    out.write_text(page, encoding="utf-8")
    return out
