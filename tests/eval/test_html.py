"""The HTML report: self-contained (figures inline, no network), and checked in a real browser.

The browser test opens a level 4 report's index.html in headless Chromium (Debian's `chromium`;
`make test-browser` installs it), takes a screenshot, and reads back what a script in the page
found: every image decoded, every table with rows. Without Chromium it skips and says so.
"""

import importlib.util
import re

import pytest

from jepa_shield.eval.browser import check_report, chromium
from jepa_shield.eval.html import to_html, write_html


def png(path):
    from PIL import Image

    Image.new("RGB", (4, 3), (200, 30, 30)).save(path)


def test_markdown_subset_becomes_html_with_inline_figures(tmp_path):
    png(tmp_path / "fig.png")
    md = """# Title with `code`

Some **bold** text & a [recording](recordings/a.rrd).

| config | success % |
|---|---|
| B1 | 50.0 [1, 99] |
| B5 | 75.0 |

- one
- two

![figure](fig.png)

![gone](missing.png)
"""
    page = to_html(md, tmp_path)
    assert "<h1>Title with <code>code</code></h1>" in page
    assert '<strong>bold</strong> text &amp; a <a href="recordings/a.rrd">recording</a>' in page
    assert page.count("<tr>") == 3 and "<td>75.0</td>" in page and "<th>success %</th>" in page
    assert "<li>one</li><li>two</li>" in page
    assert 'src="data:image/png;base64,' in page
    assert "(figure not available: missing.png)" in page and 'missing.png"' not in page


def test_index_html_needs_no_network(tmp_path):
    png(tmp_path / "fig.png")
    (tmp_path / "README.md").write_text("# R\n\n![f](fig.png)\n\n[strip](strips/x.png)\n")
    page = write_html(tmp_path / "README.md").read_text()
    assert not re.search(r"(src|href)=\"(https?:)?//", page)  # nothing fetched from anywhere
    assert all(s.startswith("data:") for s in re.findall(r'<img[^>]* src="([^"]+)"', page))
    assert "Provenance" in page and "commit" in page


needs_metaworld = pytest.mark.skipif(
    importlib.util.find_spec("metaworld") is None, reason="no metaworld"
)


@needs_metaworld
def test_level4_writes_index_html_that_links_its_recordings(level4_recorded):
    out = level4_recorded
    page = (out / "index.html").read_text()
    recordings = sorted((out / "recordings").glob("*.rrd"))
    assert len(recordings) == 2  # 1 episode x 2 configurations, record=all
    assert all(f'href="recordings/{f.name}"' in page for f in recordings)
    assert all(f"(recordings/{f.name})" in (out / "README.md").read_text() for f in recordings)
    assert page.count("<img") == 2  # the rates figure and one strip
    with pytest.raises(ValueError, match="selector"):
        from jepa_shield.eval.level4 import Level4Config, run_level4

        run_level4(Level4Config(episodes=1, configs=("B1",), record=("misses",)), out / "x")


@needs_metaworld
def test_report_renders_in_headless_chromium(level4_recorded, tmp_path):
    if chromium() is None:
        pytest.skip(
            "no chromium: `make test-browser` installs Debian's chromium and runs this test"
        )
    shot = tmp_path / "report.png"
    check = check_report(level4_recorded / "index.html", shot)
    assert check["images"] == 2 and check["decoded"] == check["images"]  # rates figure, one strip
    assert check["tables"] >= 2 and all(n > 0 for n in check["rows"])  # results, provenance
    assert shot.stat().st_size > 10_000  # a rendered page, not a blank one


def test_browser_check_sees_a_broken_image_and_an_empty_table(tmp_path):
    if chromium() is None:
        pytest.skip(
            "no chromium: `make test-browser` installs Debian's chromium and runs this test"
        )
    page = tmp_path / "index.html"
    page.write_text(
        '<html><head></head><body><img src="data:image/png;base64,AAAA">'
        "<table><tbody></tbody></table></body></html>"
    )
    assert check_report(page) == {"images": 1, "decoded": 0, "tables": 1, "rows": [0]}
