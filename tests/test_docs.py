"""The documentation's shape and its one source per figure.

- README.md may quote a measured figure only where it names the bench/README.md table it comes from, as a link
  ``[bench/README.md, "HEADING"](bench/README.md#anchor)``; every figure of the text that leads up to such a link
  (from the paragraph's start or the previous link) must be a cell of the first table under that heading, and
  the anchor must be GitHub's anchor of the heading. A figure is a decimal number with a unit (``70.8 ms``,
  ``1.82x``, ``25.5 FPS``); one that no link covers is an untraced copy.
- No line of docs/ (tables included) is longer than 300 characters.
- bench/README.md stays a reference: at most 400 lines.
"""
from __future__ import annotations

import re

import pytest

from conftest import REPO

README = (REPO / "README.md").read_text(encoding="utf-8")
BENCH = (REPO / "bench" / "README.md").read_text(encoding="utf-8")

CITATION = re.compile(r'\[bench/README\.md,\s+"([^"\]]+)"\]\(bench/README\.md#([\w-]+)\)')
FIGURE = re.compile(r"(?<![\w.])(\d+\.\d+)\s?(?:ms|x|FPS|deg|°|%|s\b|MB|GFLOP)")
MAX_DOCS_LINE = 300
MAX_BENCH_LINES = 400


def prose(markdown: str) -> str:
    """The text without fenced code blocks and inline code (commands and file names hold version numbers)."""
    text = re.sub(r"```.*?```", "", markdown, flags=re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def github_anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation but hyphens and underscores dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def table_under(markdown: str, heading: str) -> str:
    """The first table (a run of lines that start with '|') under the heading of that text, before the next heading."""
    lines = markdown.splitlines()
    starts = [i for i, line in enumerate(lines) if re.fullmatch(r"#{1,6} " + re.escape(heading), line.strip())]
    assert starts, f'bench/README.md has no heading "{heading}"'
    return first_table(lines[starts[0] + 1:], heading)


def first_table(lines: list[str], where: str) -> str:
    table = []
    for line in lines:
        if line.startswith("#"):
            break
        if line.startswith("|"):
            table.append(line)
        elif table:
            break
    assert table, f'no table under "{where}"'
    return "\n".join(table)


def cells_hold(table: str, figure: str) -> bool:
    return re.search(r"(?<![\d.])" + re.escape(figure) + r"(?![\d])", table) is not None


def cited_spans(markdown: str) -> list[tuple[str, str, str]]:
    """(heading, anchor, the text the citation covers) for every citation, paragraph by paragraph."""
    spans = []
    for paragraph in re.split(r"\n\s*\n", prose(markdown)):
        start = 0
        for m in CITATION.finditer(paragraph):
            spans.append((" ".join(m.group(1).split()), m.group(2), paragraph[start:m.start()]))
            start = m.end()
    return spans


def uncited_figures(markdown: str) -> list[str]:
    """Figures that stand after the last citation of their paragraph (or in a paragraph with none)."""
    loose = []
    for paragraph in re.split(r"\n\s*\n", prose(markdown)):
        tail = CITATION.split(paragraph)[-1] if CITATION.search(paragraph) else paragraph
        loose += [m.group(0) for m in FIGURE.finditer(tail)]
    return loose


def test_every_figure_the_readme_quotes_is_in_the_table_it_names():
    spans = cited_spans(README)
    assert len(spans) >= 3, "README.md names fewer bench/README.md tables than it quotes"
    checked = 0
    for heading, anchor, text in spans:
        assert anchor == github_anchor(heading), (heading, anchor)
        table = table_under(BENCH, heading)
        for figure in FIGURE.findall(text):
            assert cells_hold(table, figure), f'README.md quotes {figure}, which "{heading}" does not hold'
            checked += 1
    assert checked >= 6


def test_the_readme_quotes_no_figure_without_naming_its_table():
    assert uncited_figures(README) == []


def test_the_figure_check_fails_on_a_figure_the_table_does_not_hold():
    table = "| variant | ms |\n|---|---:|\n| a | **70.8** |\n| b | 1.82 |"
    assert cells_hold(table, "70.8") and cells_hold(table, "1.82")
    assert not cells_hold(table, "70.9") and not cells_hold(table, "1.8") and not cells_hold(table, "0.8")
    text = 'It took 70.9 ms ([bench/README.md, "T"](bench/README.md#t)). Later 12.5 ms, unnamed.'
    assert [figure for _, _, span in cited_spans(text) for figure in FIGURE.findall(span)] == ["70.9"]
    assert uncited_figures(text) == ["12.5 ms"]
    assert github_anchor("HOE per crop (AVX2 host)") == "hoe-per-crop-avx2-host"


def docs_files():
    return sorted((REPO / "docs").rglob("*.md"))


@pytest.mark.parametrize("path", docs_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_no_docs_line_is_over_300_characters(path):
    long = [(n, len(line)) for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
            if len(line) > MAX_DOCS_LINE]
    assert long == [], f"{path.relative_to(REPO)}: lines (number, length) over {MAX_DOCS_LINE} characters: {long}"


def test_bench_readme_is_a_reference_of_at_most_400_lines():
    assert len(BENCH.splitlines()) <= MAX_BENCH_LINES


def test_the_node_parameter_table_lists_every_parameter_with_its_default():
    from runtime.ros.node_params import PARAMETERS

    text = (REPO / "docs" / "robot_outputs.md").read_text(encoding="utf-8")
    rows = {}
    for line in table_under(text, "Parameters").splitlines()[2:]:
        name, default = (c.strip() for c in line.strip("|").split("|")[:2])
        rows[name.strip("`")] = default
    assert set(rows) == set(PARAMETERS)
    for name, (default, _) in PARAMETERS.items():
        cell = rows[name]
        if name == "model":
            assert cell == "required"
        elif isinstance(default, bool):
            assert cell == str(default).lower(), name
        elif isinstance(default, (int, float)):
            assert float(cell.split()[0]) == default, name
        elif isinstance(default, list):
            assert cell.split()[0] == f"`{default}`".replace("'", ""), name
        else:
            assert cell.split()[0] == f"`{default or chr(34) * 2}`", name


def test_the_usage_pages_speed_table_quotes_the_latency_tables():
    """docs/usage.md's "Which file to run" quotes each file's speed on the AMX and the AVX2 host: each figure is a cell
    of the bench/README.md table of that host."""
    usage = (REPO / "docs" / "usage.md").read_text(encoding="utf-8")
    table = first_table(usage[usage.index("**Which file to run.**"):].splitlines(), "Which file to run")
    hosts = {1: table_under(BENCH, "HOE per crop (AMX host)"), 2: table_under(BENCH, "HOE per crop (AVX2 host)")}
    quoted = 0
    for line in table.splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        for column, source in hosts.items():
            for figure in re.findall(r"(\d+\.\d+)x", cells[column]):
                assert cells_hold(source, figure), f"docs/usage.md quotes {figure}x, which its table does not hold"
                quoted += 1
    assert quoted >= 8
