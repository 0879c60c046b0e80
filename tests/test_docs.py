"""The documentation says only what the checkout holds.

README.md stays a short front page; every path, ``highway-loop`` command and option, and
benchmark script named in README.md and docs/*.md exists; the user pages carry no issue numbers,
work-log words or commit hashes (the dated history is docs/changelog.md); the README's
Quickstart test command is the one CI runs, and its results table is that of docs/results.md.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from training.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
PAGES = [README, *DOCS]
CHANGELOG = ROOT / "docs" / "changelog.md"
USER_PAGES = [p for p in PAGES if p != CHANGELOG]
MAX_README_LINES = 300

FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.DOTALL | re.MULTILINE)
INLINE = re.compile(r"`([^`\n]+(?:\n[^`\n]+)?)`")   # a code span, at most across one line break
LINK = re.compile(r"\]\(([^)\s]+)\)")
REPO_PATH = re.compile(r"(?<![\w./~-])((?:envs|agents|training|configs|tests|benchmarks|docs|models)/[\w./-]*"
                       r"|\.ci/run|pyproject\.toml|README\.md)")
PLACEHOLDER = re.compile(r"[A-Z]{2,}|[*?<>{}\[\]]|\.\.\.")
COMMAND = re.compile(r"(?<![\w/-])highway-loop[ \t]+([a-z][\w-]*)")
COMMAND_END = re.compile(r"`|\s&&\s|\s\|\s|;|\s#\s|\n|(?<![\w/-])highway-loop\s")
OPTION = re.compile(r"(?<![\w-])--[a-z][\w-]*")
BENCHMARK = re.compile(r"python3?\s+benchmarks/([\w-]+)\.py")
ISSUE = re.compile(r"\[\s*\d+\s+of\s+\d+\s*\]|\bissues?\s*#?\[?\d+", re.IGNORECASE)
SESSION = re.compile(r"\bsessions?\b", re.IGNORECASE)
COMMIT = re.compile(r"(?<![\w.-])[0-9a-f]{7,40}(?![\w-])")


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def _code(text: str) -> list[str]:
    """The text of every fenced block and inline code span."""
    blocks = [m.group(0) for m in FENCE.finditer(text)]
    prose = FENCE.sub("", text)
    return blocks + INLINE.findall(prose)


def _subcommands() -> dict[str, set[str]]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {name: {o for action in p._actions for o in action.option_strings} for name, p in sub.choices.items()}


def _page_id(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _repo_paths(path: Path) -> list[str]:
    found = []
    for code in _code(_text(path)):
        for m in REPO_PATH.finditer(code):
            candidate = m.group(1).rstrip(".,:;")
            if PLACEHOLDER.search(candidate):
                continue
            found.append(candidate)
    return found


@pytest.mark.parametrize("path", PAGES, ids=_page_id)
def test_named_repository_paths_exist(path):
    missing = sorted({p for p in _repo_paths(path) if not (ROOT / p).exists()})
    assert not missing, f"{_page_id(path)} names paths that are not in the checkout: {missing}"


@pytest.mark.parametrize("path", PAGES, ids=_page_id)
def test_relative_links_resolve(path):
    missing = []
    for target in LINK.findall(FENCE.sub("", _text(path))):
        if re.match(r"[a-z]+:|#", target):
            continue
        target = target.split("#", 1)[0]
        if target.startswith("runs/") or PLACEHOLDER.search(target):
            continue
        if not (path.parent / target).exists():
            missing.append(target)
    assert not missing, f"{_page_id(path)} links to files that do not exist: {missing}"


def _commands(text: str):
    """(subcommand, options written after it on its command line) for every ``highway-loop SUB``."""
    for code in _code(text):
        for m in COMMAND.finditer(code):
            rest = code[m.end():]
            end = COMMAND_END.search(rest)
            yield m.group(1), OPTION.findall(rest[:end.start()] if end else rest)


def test_the_command_scan_reads_commands_as_written():
    text = ("`highway-loop evaluate --suite --jobs 2` and\n```\npip install -e . && highway-loop drive --seed 0"
            " # --not-this\nhighway-loop report RUN --out X.md | tee --x\n```\nthe `highway-loop` command")
    assert sorted(_commands(text)) == [("drive", ["--seed"]), ("evaluate", ["--suite", "--jobs"]),
                                       ("report", ["--out"])]


@pytest.mark.parametrize("path", PAGES, ids=_page_id)
def test_named_commands_and_options_exist(path):
    subcommands = _subcommands()
    wrong = []
    for name, options in _commands(_text(path)):
        if name not in subcommands:
            wrong.append(f"highway-loop {name}: no such subcommand")
            continue
        wrong += [f"highway-loop {name} {o}: no such option" for o in options if o not in subcommands[name]]
    assert not wrong, f"{_page_id(path)}:\n" + "\n".join(sorted(set(wrong)))


def test_every_subcommand_is_in_the_readme():
    text = _text(README)
    missing = [name for name in _subcommands() if f"highway-loop {name}" not in text]
    assert not missing, f"README.md does not show: {missing}"


@pytest.mark.parametrize("path", PAGES, ids=_page_id)
def test_named_benchmark_scripts_exist(path):
    missing = sorted({name for name in BENCHMARK.findall(_text(path))
                      if not (ROOT / "benchmarks" / f"{name}.py").is_file()})
    assert not missing, f"{_page_id(path)} runs benchmarks that do not exist: {missing}"


def test_readme_is_a_short_front_page():
    n = len(_text(README).splitlines())
    assert n <= MAX_README_LINES, f"README.md has {n} lines (at most {MAX_README_LINES}: move detail to docs/)"


@pytest.mark.parametrize("path", USER_PAGES, ids=_page_id)
def test_user_pages_have_no_work_log(path):
    text = _text(path)
    found = [m.group(0) for pattern in (ISSUE, SESSION) for m in pattern.finditer(text)]
    found += [h for h in COMMIT.findall(text) if re.search(r"\d", h) and re.search(r"[a-f]", h)]
    assert not found, (f"{_page_id(path)} has issue numbers, 'session' or commit hashes {found}; "
                       "dated history goes in docs/changelog.md")


def test_the_work_log_check_finds_what_it_should():
    samples = ["issue [4 of 7]", "(issue [5 of 7])", "[3 of 7]", "issue 28", "this session", "Sessions"]
    assert all(ISSUE.search(s) or SESSION.search(s) for s in samples)
    assert not any(ISSUE.search(s) or SESSION.search(s) for s in ["7 of the 20 seeds", "the issue's target"])
    assert COMMIT.findall("at 0349305, then f3967ff") == ["0349305", "f3967ff"]


def _quickstart_commands() -> list[str]:
    section = re.search(r"^## Quickstart\n(.*?)(?=^## )", _text(README), re.DOTALL | re.MULTILINE)
    assert section, "README.md has no '## Quickstart' section"
    block = FENCE.search(section.group(1))
    assert block, "the Quickstart has no code block"
    return [line for line in block.group(0).splitlines()[1:-1] if line.strip()]


def test_quickstart_test_command_is_what_ci_runs():
    ci = [line for line in _text(ROOT / ".ci" / "run").splitlines() if line.strip() and not line.startswith("#")]
    commands = _quickstart_commands()
    assert len(commands) == 2, commands
    assert commands[1] == ci[-1], f"README Quickstart: {commands[1]!r}\n.ci/run: {ci[-1]!r}"


def _table_after(text: str, heading: str) -> list[list[str]]:
    lines = text.split(heading, 1)[1].splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip().strip("|").split("|")])
    return rows[2:]   # past the header and its rule


def test_readme_results_are_those_of_the_results_page():
    page = {row[0]: row[-1] for row in _table_after(_text(ROOT / "docs" / "results.md"), "## Benchmark score")}
    readme = _table_after(_text(README), "## Results")
    assert readme, "README.md has no results table"
    for agent_cell, ours, test_population in readme:
        agent = re.search(r"[a-z_]+", agent_cell).group(0)
        assert ours == page[agent], f"{agent}: README {ours}, docs/results.md {page[agent]}"
        expected = page.get(f"{agent} (test traffic)", "–")
        assert test_population == expected, (f"{agent} (test traffic): README {test_population}, "
                                             f"docs/results.md {expected}")
    drivers = {name for name in page if not name.startswith("*") and "(" not in name}
    listed = {re.search(r"[a-z_]+", row[0]).group(0) for row in readme}
    assert listed == drivers, f"README lists {sorted(listed)}, docs/results.md {sorted(drivers)}"
