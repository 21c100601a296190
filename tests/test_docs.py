"""The docs stay true to the repository: every file a doc or docstring cites exists in it, every
`jepa-shield ...` command in the README and docs/ parses against the CLI, and the README stays a
short user's README."""

from __future__ import annotations

import ast
import io
import re
import shlex
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "jepa_shield"
README_MAX_LINES = 220
# Files the commands write (not committed), which docs may name as outputs.
GENERATED = ("reports/demo/",)
# Documents outside the repository that a doc names as such (never cited as a file to open).
OUTSIDE = {"docs/architecture.md": {"DESIGN.md"}}
# A cited file: a path of word characters, dots, dashes and slashes ending in one of these.
CITED = re.compile(r"(?<![\w./{}$<-])((?:\.\./)*[\w.-]+(?:/[\w.-]+)*\.(?:md|py|yaml|toml|png))\b")
DOC_FILES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
PY_DIRS = ("src", "tests", "benchmarks", "scripts")


def _docstrings_and_comments(path: Path) -> str:
    """The prose of a Python file: its docstrings and comments (not its string literals)."""
    text = path.read_text()
    if not CITED.search(text):
        return ""
    parts = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                parts.append(doc)
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.COMMENT:
            parts.append(tok.string)
    return "\n".join(parts)


def _exists(cited: str, source: Path) -> bool:
    if "*" in cited or cited.startswith(GENERATED):
        return True
    if cited in OUTSIDE.get(source.relative_to(ROOT).as_posix(), ()):
        return True
    if "/" not in cited and not cited.endswith((".md", ".py")):
        return True  # a bare data file name (`config.yaml` of a run): an output, not a citation
    bases = [source.parent, ROOT, PACKAGE, ROOT / "tests", ROOT / "benchmarks"]
    return any((base / cited).exists() and (base / cited).resolve().is_relative_to(ROOT)
               for base in bases)


def cited_missing(sources: list[tuple[Path, str]]) -> list[str]:
    """`file: path` for every cited path that exists nowhere it could be relative to."""
    return sorted({f"{src.relative_to(ROOT)}: {c}" for src, text in sources
                   for c in CITED.findall(text) if not _exists(c, src)})


def _sources() -> list[tuple[Path, str]]:
    out = [(p, p.read_text()) for p in DOC_FILES]
    for d in PY_DIRS:
        out += [(p, _docstrings_and_comments(p)) for p in sorted((ROOT / d).rglob("*.py"))]
    return out


def test_every_cited_file_exists() -> None:
    missing = cited_missing(_sources())
    assert not missing, "cited files that are not in the repository:\n" + "\n".join(missing)


def test_the_citation_check_finds_a_missing_file() -> None:
    src = PACKAGE / "sim" / "env.py"
    text = "see sim/registry.py and CONTRACTS.md, ../shared/DESIGN.md, docs/architecture.md"
    assert cited_missing([(src, text)]) == [
        "src/jepa_shield/sim/env.py: ../shared/DESIGN.md",
        "src/jepa_shield/sim/env.py: CONTRACTS.md",
    ]


def test_readme_is_short() -> None:
    n = len((ROOT / "README.md").read_text().splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines (at most {README_MAX_LINES})"


# ------------------------------------------------------------------------------------------
# Commands
# ------------------------------------------------------------------------------------------
def doc_commands(text: str) -> tuple[list[str], list[str]]:
    """`jepa-shield ...` command lines of a markdown text, as (in code blocks, in inline code):
    continuation lines joined, comments, optional `[...]` parts and `...` elisions dropped."""
    blocks = re.findall(r"^```[^\n]*\n(.*?)^```", text, flags=re.M | re.S)
    prose = re.sub(r"^```[^\n]*\n.*?^```", "", text, flags=re.M | re.S)
    lines = [re.sub(r"(^|\s)#.*", "", ln)  # shell comments dropped
             for b in blocks for ln in re.sub(r"\\\n", " ", b).split("\n")]
    in_blocks = [m for ln in lines for m in re.findall(r"(jepa-shield .+)", ln)]
    inline = re.findall(r"`(jepa-shield [^`]+)`", prose)

    def clean(cmds: list[str]) -> list[str]:
        out = {" ".join(re.sub(r"\[[^\]]*\]", "", c.replace("\\|", "|")).split()) for c in cmds}
        return sorted(c for c in out if "..." not in c)

    return clean(in_blocks), clean(inline)


def parse_command(line: str, complete: bool = True) -> dict[str, object]:
    """Parse (never run) one command line against the CLI; raises the CLI's usage error.
    `complete=False` accepts a mention that leaves out required options."""
    import typer.main
    from typer._click.exceptions import MissingParameter

    from jepa_shield.cli import app

    cmd = typer.main.get_command(app)
    args = shlex.split(line)[1:]
    name = "jepa-shield"
    while True:
        try:
            ctx = cmd.make_context(name, list(args))
        except MissingParameter:
            if complete:
                raise
            return {}
        if not hasattr(cmd, "resolve_command"):  # a leaf command: its parsed options
            return dict(ctx.params)
        name, sub, args = cmd.resolve_command(ctx, [*ctx._protected_args, *ctx.args])
        assert sub is not None, line
        cmd = sub


@pytest.mark.parametrize("doc", DOC_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_doc_commands_parse(doc: Path) -> None:
    """Commands in code blocks and the README's commands run as written; the other docs'
    inline mentions may leave out required options but name only options that exist."""
    in_blocks, inline = doc_commands(doc.read_text())
    for line in in_blocks:
        parse_command(line)
    for line in inline:
        parse_command(line, complete=doc.name == "README.md")


def test_the_command_check_rejects_what_the_cli_rejects() -> None:
    assert parse_command("jepa-shield eval level2 --data D --out R --seeds 0 --seeds 1")[
        "seeds"] == [0, 1]
    for bad in ("jepa-shield eval level2 --data D --out R --seeds 0 1",  # lists repeat the flag
                "jepa-shield collect --suite mw10",  # --out is required
                "jepa-shield train --data D --out R --no-such-flag"):
        with pytest.raises(Exception, match=r"extra argument|Missing|No such option"):
            parse_command(bad)
    assert parse_command("jepa-shield collect --suite mw10", complete=False) == {}
    with pytest.raises(Exception, match="No such option"):
        parse_command("jepa-shield collect --no-such-flag", complete=False)
    text = ("run `jepa-shield demo [--profile a\\|b] --out DIR` or `jepa-shield x ... y`\n"
            "```bash\n.venv/bin/jepa-shield keys --out K \\\n    --client r  # comment\n"
            "rerun x.rrd  # or `jepa-shield view --open`\n```\n")
    assert doc_commands(text) == (["jepa-shield keys --out K --client r"],
                                  ["jepa-shield demo --out DIR"])
