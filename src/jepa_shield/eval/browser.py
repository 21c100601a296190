"""Open an HTML report in headless Chromium: what a reader's browser decodes, and a screenshot.

    python -m jepa_shield.eval.browser reports/demo/index.html --screenshot shot.png

A copy of the page gets a script that, once the page has loaded, writes into the DOM how many
images it has and decoded and how many body rows each table has; Chromium dumps the DOM and this
module reads that back. The browser runs without network services (no sync, updates or
background requests). Chromium is Debian's `chromium` package (`make test-browser` installs it).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

CHECK = """<script>
window.addEventListener("load", () => {
  const imgs = [...document.images];
  const tables = [...document.querySelectorAll("table")];
  const out = document.createElement("pre");
  out.id = "report-check";
  out.textContent = JSON.stringify({
    images: imgs.length,
    decoded: imgs.filter(i => i.complete && i.naturalWidth > 0).length,
    tables: tables.length,
    rows: tables.map(t => t.querySelectorAll("tbody tr").length),
  });
  document.body.appendChild(out);
});
</script></body>"""


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _run(exe: str, page: Path, profile: Path, *args: str) -> subprocess.CompletedProcess[str]:
    flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--hide-scrollbars",
        f"--user-data-dir={profile}",
        "--virtual-time-budget=5000",
    ]
    return subprocess.run(
        [exe, *flags, *args, page.resolve().as_uri()], capture_output=True, text=True, timeout=180
    )


def check_report(
    index: str | Path, screenshot: str | Path | None = None, window: tuple[int, int] = (1280, 2200)
) -> dict[str, Any]:
    """Images (found, decoded) and rows per table of `index` as Chromium renders it; with
    `screenshot`, a PNG of the page's top in a window of `window` pixels."""
    exe = chromium()
    if exe is None:
        raise RuntimeError("no chromium (Debian: apt-get install chromium; or `make test-browser`)")
    index = Path(index)
    with tempfile.TemporaryDirectory() as tmp:
        # The checked copy resolves relative links against the report's own directory.
        base = f'<head><base href="{index.resolve().parent.as_uri()}/">'
        page = Path(tmp) / "check.html"
        page.write_text(index.read_text().replace("<head>", base, 1).replace("</body>", CHECK, 1))
        dom = _run(exe, page, Path(tmp) / "profile", "--dump-dom")
        m = re.search(r'<pre id="report-check">(.*?)</pre>', dom.stdout, re.S)
        if m is None:
            raise RuntimeError(f"chromium returned no check result: {dom.stderr[-1000:]}")
        result: dict[str, Any] = json.loads(m.group(1).replace("&quot;", '"'))
        if screenshot is not None:
            _run(
                exe,
                index,
                Path(tmp) / "profile",
                f"--screenshot={Path(screenshot).resolve()}",
                f"--window-size={window[0]},{window[1]}",
            )
    return result


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("index")
    ap.add_argument("--screenshot")
    a = ap.parse_args()
    r = check_report(a.index, a.screenshot)
    print(json.dumps(r))
    sys.exit(0 if r["decoded"] == r["images"] and all(r["rows"]) else 1)
