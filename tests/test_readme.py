"""The README stays true: its Python tour runs as written, and its Layout block names every file."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")

# Where the Layout block must account for every file; build products and caches are not files of
# the project.
LISTED_DIRS = ("rust", "python", "tests", "benches", "docs", ".ci", ".cargo")
IGNORED = re.compile(r"(__pycache__|\.pyc$|\.so$|\.pyd$|\.egg-info|/\.)")


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def _layout_block() -> str:
    section = README.split("## Layout", 1)
    assert len(section) == 2, "the README has no Layout section"
    blocks = re.findall(r"```\n(.*?)```", section[1], flags=re.S)
    assert blocks, "the README's Layout section has no block"
    return blocks[0]


def layout_paths(block: str) -> set[str]:
    """The paths a tree block names: indentation of two spaces a level, names before a gap of
    two spaces (several names on a line share the directory), a name ending in / opens a level."""
    paths: set[str] = set()
    stack: list[tuple[int, str]] = []
    for line in block.splitlines():
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip(" "))
        names = re.split(r" {2,}", line.strip(), maxsplit=1)[0].split()
        while stack and stack[-1][0] >= indent:
            stack.pop()
        parent = stack[-1][1] if stack else ""
        for name in names:
            paths.add(parent + name.rstrip("/") if not name.endswith("/") else parent + name)
        if len(names) == 1 and names[0].endswith("/"):
            stack.append((indent, parent + names[0]))
    return paths


def _project_files() -> set[str]:
    try:
        out = subprocess.run(
            ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return {f for f in out if f.split("/", 1)[0] in LISTED_DIRS and not IGNORED.search("/" + f)}


def test_layout_tree_parser_reads_nesting_and_shared_lines():
    block = "rust/  core\n  lib.rs  root\n  scalar/\n    real.rs dd.rs  both\n  api.rs\nREADME.md\n"
    assert layout_paths(block) == {
        "rust/",
        "rust/lib.rs",
        "rust/scalar/",
        "rust/scalar/real.rs",
        "rust/scalar/dd.rs",
        "rust/api.rs",
        "README.md",
    }


def test_layout_block_lists_every_file_and_only_files_that_exist():
    listed = layout_paths(_layout_block())
    files = _project_files()
    missing = sorted(files - listed)
    assert not missing, f"files the README's Layout block does not list: {missing}"
    ghosts = sorted(p for p in listed if not (ROOT / p).exists())
    assert not ghosts, f"the README's Layout block lists what does not exist: {ghosts}"


@pytest.mark.parametrize("i", range(len(_blocks("python"))))
def test_tour_runs_as_written(i, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where a block's files (plots) go
    code = _blocks("python")[i]
    ns: dict = {}
    exec(compile(code, f"README.md python block {i}", "exec"), ns)
    if "wall" in ns:  # the Monte Carlo tour: its figures as the comments give them
        from carom.montecarlo import experiments

        first = ns["mc"].run(ns["wall"], 1_000_000, seed=1)
        lo, hi = first["v"].ci(0.999)
        assert lo[0] < experiments.wall().truth["v[0]"] < hi[0]
        assert first.status_counts[ns["carom"].Status.SEPARATING] == 404
        assert (tmp_path / "wall.png").stat().st_size > 10_000
        assert ns["s"]["speed"].count == 10**7
    if "P" in ns:  # the tour's last steps ran: the map and the Monte Carlo-sized batch
        assert ns["P"].shape == (3, 3)
        assert ns["ok"].any()
