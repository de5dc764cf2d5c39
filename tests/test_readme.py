"""The README: the Quick start block is exactly the two lines CI and users run, and the
workflow shows every command of the contract, each with options its parser accepts."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from optcal.cli import COMMANDS, build_parser

README = Path(__file__).resolve().parents[1] / "README.md"
QUICK_START = [
    "python -m venv .venv && . .venv/bin/activate && pip install . && optcal demo",
    "sh tests/system-packages.sh && python -m venv .venv && . .venv/bin/activate && "
    "pip install '.[test]' && python -m pytest -q -n 2 --dist loadfile",
]
CONTRACT = ("plan", "simulate", "identify", "evaluate", "compensate", "report", "fk",
            "export-urdf", "import-urdf", "demo", "program")


def _section(text: str, heading: str) -> str:
    start = text.index(f"## {heading}\n")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def _workflow_lines() -> list[str]:
    block = re.findall(r"```\n(.*?)```", _section(README.read_text(), "The workflow"), re.S)[0]
    joined = block.replace("\\\n", " ")
    return [line.strip() for line in joined.splitlines() if line.strip().startswith("optcal ")]


def test_quick_start_is_one_block_with_the_two_lines():
    section = _section(README.read_text(), "Quick start")
    blocks = re.findall(r"```[a-z]*\n(.*?)```", section, re.S)
    assert len(blocks) == 1
    assert blocks[0].splitlines() == QUICK_START


def test_workflow_shows_every_contract_command():
    shown = {line.split()[1] for line in _workflow_lines()}
    assert set(CONTRACT) <= shown <= set(COMMANDS)


@pytest.mark.parametrize("line", _workflow_lines())
def test_workflow_lines_parse(line):
    words = shlex.split(line.replace("$R", "robot.yaml").replace("$P", "plate.yaml"))
    build_parser().parse_args(words[1:])  # exits (SystemExit) on an unknown option


def test_pictures_exist_and_are_small():
    names = re.findall(r"\]\((docs/[^)]+\.png)\)", README.read_text())
    assert names
    for name in names:
        path = README.parent / name
        assert path.is_file() and path.stat().st_size < 300_000, name


def test_figures_are_those_of_the_results_files():
    """Every figure in the README's figures block comes from a benchmark's results file."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "results", README.parent / "benchmarks" / "results.py")
    results = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(results)
    block = results.readme_block(README.read_text())
    assert block == results.render()
    assert block.count("\n- `") + 1 >= 10  # one item per benchmark with a results file


def test_no_figures_typed_elsewhere_in_the_readme():
    """Outside the generated block, no measured figure: no 'N ms', 'N s', 'Nx faster'."""
    text = README.read_text()
    start = text.index("<!-- figures: start")
    end = text.index("<!-- figures: end -->")
    outside = text[:start] + text[end:]
    found = re.findall(r"\b\d+(?:\.\d+)? ?(?:ms|x faster|x better)\b", outside)
    assert not found, found


DOCS = README.parent / "docs"


def _subparsers() -> dict:
    import argparse

    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _command_sections() -> dict[str, str]:
    """{command: its section of docs/commands.md}."""
    text = (DOCS / "commands.md").read_text()
    parts = re.split(r"^## `optcal ([a-z-]+)`\n", text, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2], strict=True))


def test_every_command_is_documented_and_every_documented_command_exists():
    assert list(_command_sections()) == list(COMMANDS)


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_option_of_a_command_is_in_its_section_of_the_docs(name):
    section = _command_sections()[name]
    options = [o for a in _subparsers()[name]._actions for o in a.option_strings
               if o.startswith("--") and o not in ("--help", "--debug")]
    missing = [o for o in options if not re.search(rf"`{re.escape(o)}[ `=]", section)]
    assert not missing, f"optcal {name}: {missing} not in docs/commands.md"


def test_the_options_every_command_takes_are_documented():
    preamble = (DOCS / "commands.md").read_text().split("\n## ")[0]
    for option in ("--help", "-h", "--debug", "--version"):
        assert f"`{option}`" in preamble or f" {option}`" in preamble, option


@pytest.mark.parametrize("path", [README, *sorted(DOCS.glob("*.md"))], ids=lambda p: p.name)
def test_the_docs_point_to_nothing_outside_the_repository(path):
    text = path.read_text()
    assert "shared/" not in text and "../" not in text, path.name
    for target in re.findall(r"\]\(([^)#]+)", text):  # every relative link resolves
        if "://" not in target:
            assert (path.parent / target).exists(), f"{path.name}: {target}"
