"""The report's Markdown as a standalone HTML page."""

from __future__ import annotations

from pathlib import Path

_STYLE = (
    "body{font-family:sans-serif;max-width:1100px;margin:auto;padding:0 1em}"
    "table{border-collapse:collapse;margin:.5em 0}th,td{border:1px solid #ccc;padding:3px 6px}"
    "th{background:#f3f3f3}img{max-width:100%}code{background:#f3f3f3;padding:0 2px}"
)


def render_html(md: list[str]) -> str:
    """The report's Markdown as a standalone HTML page (CommonMark + GitHub tables, raw HTML not passed through)."""
    from markdown_it import MarkdownIt

    body = MarkdownIt("commonmark", {"html": False}).enable("table").render("\n".join(md))
    head = f"<meta charset='utf-8'><title>JEDP-RL report</title><style>{_STYLE}</style>"
    return f"<!doctype html><html><head>{head}</head><body>\n{body}</body></html>\n"


def write_html(out: Path, md: list[str]) -> None:
    (out / "report.html").write_text(render_html(md))
