"""One self-contained `index.html` per report, from the report's own markdown.

Every evaluation command writes a markdown report (README.md) from its results; this module turns
that same text into HTML that opens without network access: figures are embedded as base64 data
URIs, tables keep their rows, links to recordings and strips stay relative to the report, and a
provenance block says which code and command produced it. Only the markdown the reports use is
understood: headings, paragraphs, pipe tables, lists, images, links, bold and code spans.
"""

from __future__ import annotations

import base64
import html
import platform
import re
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml"}
_IMAGE = re.compile(r"!\[([^\]]*)\]\(([^)\s]+)\)")
_LINK = re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)")
_BOLD = re.compile(r"\*\*(.+?)\*\*")
_CODE = re.compile(r"`([^`]+)`")

STYLE = """
body { font: 15px/1.45 system-ui, sans-serif; max-width: 1180px; margin: 1.5em auto; padding: 0 1em;
       color: #1d2330; }
h1 { font-size: 1.6em; border-bottom: 2px solid #2e86de; padding-bottom: .2em; }
h2 { font-size: 1.3em; margin-top: 1.6em; border-bottom: 1px solid #ccd; }
h3 { font-size: 1.1em; }
.table { overflow-x: auto; margin: .8em 0; }
table { border-collapse: collapse; font-size: 13px; }
th, td { border: 1px solid #ccd; padding: 3px 7px; text-align: right; white-space: nowrap; }
th { background: #eef2f8; } td:first-child, th:first-child { text-align: left; }
tr:nth-child(even) td { background: #f8f9fc; }
img { max-width: min(100%, 900px); height: auto; display: block; margin: .6em 0; }
code { background: #f0f2f6; padding: 0 3px; border-radius: 3px; }
.missing { color: #a33; font-style: italic; }
.provenance { font-size: 12px; color: #556; border-top: 1px solid #ccd; margin-top: 2em; }
"""


def provenance() -> dict[str, str]:
    """Which code and command produced a report: git commit (and whether the tree was dirty),
    the command line, the time, Python and the platform."""
    root = Path(__file__).resolve().parent

    def git(*args: str) -> str:
        try:
            r = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10)
            return r.stdout.strip() if r.returncode == 0 else ""
        except (OSError, subprocess.SubprocessError):
            return ""

    commit = git("rev-parse", "HEAD") or "unknown (not a git checkout)"
    dirty = " (uncommitted changes)" if git("status", "--porcelain", "--untracked-files=no") else ""
    return {
        "commit": commit + dirty,
        "command": " ".join(["jepa-shield", *sys.argv[1:]]),
        "written": datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
    }


def write_html(markdown_path: str | Path) -> Path:
    """Write index.html beside a markdown report; images are resolved relative to it."""
    md_path = Path(markdown_path)
    base = md_path.parent
    text = md_path.read_text()
    title = next((ln[2:].strip() for ln in text.splitlines() if ln.startswith("# ")), base.name)
    body = to_html(text, base)
    rows = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
        for k, v in provenance().items()
    )
    page = (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f'<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(_plain(title))}</title><style>{STYLE}</style></head><body>\n{body}\n"
        f'<div class="provenance"><h3>Provenance</h3><table>{rows}</table></div>\n</body></html>\n'
    )
    out = base / "index.html"
    out.write_text(page)
    return out


def to_html(text: str, base: Path) -> str:
    """The report's markdown subset as HTML; local images inline, missing ones named as such."""
    out: list[str] = []
    para: list[str] = []
    lines = text.splitlines()

    def flush() -> None:
        if para:
            out.append(f"<p>{_inline(' '.join(para), base)}</p>")
            para.clear()

    i = 0
    while i < len(lines):
        line = lines[i].rstrip()
        if not line.strip():
            flush()
        elif m := re.match(r"(#{1,4}) (.*)", line):
            flush()
            n = len(m.group(1))
            out.append(f"<h{n}>{_inline(m.group(2), base)}</h{n}>")
        elif line.lstrip().startswith("|"):
            flush()
            block = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                block.append(lines[i].strip())
                i += 1
            out.append(_table(block, base))
            continue
        elif line.lstrip().startswith("- "):
            flush()
            items = []
            while i < len(lines) and lines[i].lstrip().startswith("- "):
                items.append(f"<li>{_inline(lines[i].lstrip()[2:], base)}</li>")
                i += 1
            out.append("<ul>" + "".join(items) + "</ul>")
            continue
        else:
            para.append(line.strip())
        i += 1
    flush()
    return "\n".join(out)


def _cells(row: str) -> list[str]:
    return [c.strip() for c in row.strip().strip("|").split("|")]


def _table(block: list[str], base: Path) -> str:
    header, body = block[0], [r for r in block[1:] if not re.fullmatch(r"\|?[\s:|-]+\|?", r)]
    head = "".join(f"<th>{_inline(c, base)}</th>" for c in _cells(header))
    rows = "".join(
        "<tr>" + "".join(f"<td>{_inline(c, base)}</td>" for c in _cells(r)) + "</tr>" for r in body
    )
    table = f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"
    return f'<div class="table">{table}</div>'


def _inline(text: str, base: Path) -> str:
    """Escape, then images (inlined), links, bold and code spans."""
    parts: list[str] = []
    pos = 0
    for m in _IMAGE.finditer(text):
        parts.append(_spans(text[pos : m.start()]))
        parts.append(_image(m.group(1), m.group(2), base))
        pos = m.end()
    parts.append(_spans(text[pos:]))
    return "".join(parts)


def _spans(text: str) -> str:
    links: list[str] = []

    def keep(m: re.Match[str]) -> str:
        links.append(
            f'<a href="{html.escape(m.group(2), quote=True)}">{html.escape(m.group(1))}</a>'
        )
        return f"\x00{len(links) - 1}\x00"

    s = html.escape(_LINK.sub(keep, text), quote=False)
    s = _CODE.sub(r"<code>\1</code>", _BOLD.sub(r"<strong>\1</strong>", s))
    return re.sub(r"\x00(\d+)\x00", lambda m: links[int(m.group(1))], s)


def _image(alt: str, src: str, base: Path) -> str:
    path = base / src
    mime = MIME.get(path.suffix.lower())
    if src.startswith(("http://", "https://")) or mime is None or not path.is_file():
        return f'<span class="missing">(figure not available: {html.escape(src)})</span>'
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(alt, quote=True)}" src="data:{mime};base64,{data}">'


def _plain(text: str) -> str:
    return _CODE.sub(r"\1", _BOLD.sub(r"\1", text))
