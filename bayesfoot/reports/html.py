"""A self-contained HTML page (inline CSS, PNG figures as base64 data URIs, no scripts, no external files)
and atomic replacement of an output directory."""

from __future__ import annotations

import base64
import html
import os
import shutil
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from bayesfoot.errors import BayesfootError

CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1180px;margin:1.5em auto;
 padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.45em;margin:.2em 0}h2{border-bottom:2px solid #ddd;padding-bottom:.2em;margin-top:1.8em}
section:first-of-type h2{margin:.4em 0 .5em 0}
h3{margin-bottom:.3em}
.banner{background:#b00020;color:#fff;font-weight:bold;padding:.45em 1em;font-size:1.05em;border-radius:4px;
 letter-spacing:.03em}
.ok{background:#e6f4ea;border-left:5px solid #1e8e3e;padding:.5em .9em}
.fail{background:#fdecea;border-left:5px solid #b00020;padding:.5em .9em}
.note{color:#555;font-size:.92em;margin:.5em 0 .2em 0}
table{border-collapse:collapse;font-size:.8em;margin:.3em 0 .9em 0;line-height:1.25}
th,td{border:1px solid #ccc;padding:2px 7px;text-align:right}th{background:#f2f2f2}
td:first-child,th:first-child,td.t{text-align:left}
figure{margin:1em 0 1.6em 0}figure img{max-width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:.9em;color:#444;margin-top:.3em}
nav{font-size:.85em}nav a{margin-right:.9em}
.cols{display:flex;gap:1.2em;align-items:flex-start}.cols>div{flex:0 1 auto;min-width:0}
.cols>div:first-child{flex:0 0 auto;max-width:52%}.cols figure{margin-top:0}
.scroll{overflow-x:auto;max-width:100%}
.verdict{font-size:1.02em;font-weight:bold;margin:0 0 .4em 0}
"""


@dataclass
class Block:
    """One piece of a section: a paragraph, a table or a figure."""

    kind: str  # "p", "note", "ok", "fail", "table", "figure", "columns"
    text: str = ""
    table: pd.DataFrame | None = None
    png: bytes = b""
    file: str = ""  # name of the PNG/CSV written beside the HTML
    columns: list[list[Block]] = field(default_factory=list)  # kind "columns": blocks side by side


@dataclass
class Section:
    title: str
    anchor: str
    blocks: list[Block] = field(default_factory=list)

    def p(self, text: str, kind: str = "p") -> Section:
        self.blocks.append(Block(kind, text=text))
        return self

    def table(self, df: pd.DataFrame, caption: str, file: str = "") -> Section:
        self.blocks.append(Block("table", text=caption, table=df, file=file))
        return self

    def figure(self, png: bytes, caption: str, file: str) -> Section:
        self.blocks.append(Block("figure", text=caption, png=png, file=file))
        return self

    def columns(self, *parts: Section) -> Section:
        """The blocks of each of ``parts`` side by side (one column each; they wrap on a narrow page)."""
        self.blocks.append(Block("columns", columns=[list(p.blocks) for p in parts]))
        return self


def _fmt(x) -> str:
    if isinstance(x, float | np.floating):
        if x != x:  # nan
            return "–"
        return f"{x:.4g}"
    return str(x)


def table_html(df: pd.DataFrame) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in df.columns)
    def cell(v) -> str:
        numeric = isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
        return f"<td>{html.escape(_fmt(v))}</td>" if numeric else f'<td class="t">{html.escape(_fmt(v))}</td>'

    rows = "".join("<tr>" + "".join(cell(v) for v in r) + "</tr>" for r in df.itertuples(index=False))
    return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"


def _block_html(b: Block) -> str:
    if b.kind == "columns":
        return ('<div class="cols">' + "".join("<div>" + "".join(_block_html(c) for c in col) + "</div>"
                                               for col in b.columns) + "</div>")
    if b.kind.split()[0] in ("p", "note", "ok", "fail"):  # "ok verdict": two CSS classes
        cls = "" if b.kind == "p" else f' class="{b.kind}"'
        return f"<p{cls}>{html.escape(b.text)}</p>"
    if b.kind == "table":
        link = f' <a href="{html.escape(b.file)}">CSV</a>' if b.file else ""
        return f'<p class="note">{html.escape(b.text)}{link}</p><div class="scroll">{table_html(b.table)}</div>'
    if b.kind == "figure":
        data = base64.b64encode(b.png).decode("ascii")
        return (f'<figure><img alt="{html.escape(b.file)}" src="data:image/png;base64,{data}">'
                f"<figcaption>{html.escape(b.text)}</figcaption></figure>")
    raise ValueError(f"unknown block kind {b.kind!r}")


def render_page(title: str, banner: str | None, sections: list[Section]) -> str:
    """The whole page as one string (UTF-8)."""
    nav = " ".join(f'<a href="#{s.anchor}">{html.escape(s.title)}</a>' for s in sections)
    body = [f"<h1>{html.escape(title)}</h1>"]
    if banner:
        body.append(f'<div class="banner">{html.escape(banner)}</div>')
    body.append(f"<nav>{nav}</nav>")
    for s in sections:
        body.append(f'<section id="{s.anchor}"><h2>{html.escape(s.title)}</h2>')
        body.extend(_block_html(b) for b in s.blocks)
        body.append("</section>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def replace_directory(tmp: Path, out: Path, marker: str) -> None:
    """Move the finished directory ``tmp`` to ``out``; an existing ``out`` must be an earlier output
    (holds ``marker``) or empty, and is replaced whole (never a mix of old and new files)."""
    check_output_dir(out, marker)
    if out.exists():
        old = out.with_name(f".{out.name}.old-{uuid.uuid4().hex[:8]}")
        os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)


def check_output_dir(out: Path, marker: str) -> None:
    """Refuse an ``--out`` that is a file or a non-empty directory that is not an earlier output."""
    if out.exists():
        if not out.is_dir():
            raise BayesfootError(f"--out {out}: exists and is not a directory")
        if any(out.iterdir()) and not (out / marker).exists():
            raise BayesfootError(f"--out {out}: directory exists and is not a bayesfoot output (no {marker}); "
                                 "choose another --out")


def new_temp_dir(out: Path) -> Path:
    parent = out.resolve().parent
    if not parent.is_dir():
        raise BayesfootError(f"--out {out}: directory {parent} does not exist")
    tmp = parent / f".{out.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    return tmp
