"""Every figure of the docs is rebuilt by one line of the Makefile's ``figures`` target from the tidy
tables in git, and the raw run folders stay out of git."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from avgm_arms.cli import main

ROOT = Path(__file__).resolve().parents[1]
SCREENSHOTS = ("recording_",)  # Rerun screenshots (tools/screenshot_rrd.py), not data figures


def figure_commands() -> list[list[str]]:
    """The ``figures`` recipe of the Makefile as argument lists (its ``$(NAME)`` variables expanded, as make
    would): ``compare ...`` for a ``$(C)`` line, ``tools/NAME.py ...`` for a ``$(BIN)/python tools/NAME.py``
    line."""
    text = re.sub(r"\\\n\s*", " ", (ROOT / "Makefile").read_text())  # join continued lines
    recipe = text.split("\nfigures:", 1)[1].split("\n\n", 1)[0].splitlines()[1:]
    variables = dict(re.findall(r"^(\w+) := (.*)$", text, re.M))

    def expand(value: str) -> str:
        return re.sub(r"\$\((\w+)\)", lambda m: m[0] if m[1] in ("C", "BIN") else expand(variables[m[1]]), value)

    commands = []
    for line in recipe:
        line = expand(line.strip())
        if line.startswith("$(BIN)/python tools/"):
            commands.append(shlex.split(line.removeprefix("$(BIN)/python ")))
            continue
        assert line.startswith("$(C) "), line
        commands.append(["compare", *shlex.split(line.removeprefix("$(C) "))])
    return commands


def referenced_figures() -> set[str]:
    pages = [ROOT / "README.md", *(ROOT / "docs").rglob("*.md")]
    names = set()
    for page in pages:
        names |= set(re.findall(r"!\[[^\]]*\]\((?:[./]*)(?:docs/)?figures/([^)]+\.png)\)", page.read_text()))
    return names


def test_every_docs_figure_is_rebuilt_from_the_tidy_tables_in_git(tmp_path, capsys):
    tracked = set(subprocess.run(["git", "ls-files", "results"], cwd=ROOT, capture_output=True, text=True,
                                 check=True).stdout.split())
    built = {}
    for argv in figure_commands():
        for i, arg in enumerate(argv):
            if arg.startswith("results/") and argv[i - 1] != "--out":
                for part in arg.split(","):  # a tool's column may join several tables
                    assert part in tracked, f"{part}: a figure's source must be a tidy table in git"
            if arg.startswith("docs/figures/"):
                built[arg.removeprefix("docs/figures/")] = argv[i] = str(tmp_path / Path(arg).name)
            if argv[i - 1] == "--out":  # a tool's own tables go to the test's folder
                argv[i] = str(tmp_path / "out")
        if argv[0] == "compare":
            assert main(argv) == 0
        else:
            subprocess.run([sys.executable, str(ROOT / argv[0]), *argv[1:]], cwd=ROOT, check=True, capture_output=True)
    capsys.readouterr()
    for name, path in built.items():
        assert Path(path).stat().st_size > 10_000, name
    wanted = {n for n in referenced_figures() if not n.startswith(SCREENSHOTS)}
    assert wanted and wanted <= set(built), f"figures without a command: {sorted(wanted - set(built))}"
    assert set(built) <= {p.name for p in (ROOT / "docs" / "figures").iterdir()}  # and committed ones


def test_raw_run_folders_are_not_in_git():
    files = subprocess.run(["git", "ls-files", "results"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    assert len(files) <= 200
    raw = [f for f in files if f.endswith(("/metrics.csv", "/config.yaml", "/summary.json", ".log"))]
    assert not raw, raw[:5]


@pytest.mark.parametrize("study", sorted(p.parent.relative_to(ROOT / "results").as_posix()
                                          for p in (ROOT / "results").glob("**/runs.csv")))
def test_every_tidy_table_reads_back(study):
    from avgm_arms.compare import read_tidy

    runs = read_tidy(ROOT / "results" / study / "runs.csv")
    assert runs and all(r.final for r in runs)
    assert all(r.key("commit") for r in runs)  # a commit or "none recorded", never blank
