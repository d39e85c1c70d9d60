"""Every `cogrnav ...` command printed in the README and docs/ parses.

The first wave's README printed a resume command that no longer parsed while its tests passed
(they passed extra flags). Most documented commands take minutes to hours, so they cannot all
run here; this test runs each one through ``cogrnav.cli.main`` exactly as printed up to the
point where its verb has parsed the flags (tyro, the one parser every verb uses), and stops it
there. A renamed or removed flag, a wrong value type or an unknown verb fails with the file and
line. Range checks that run after parsing are not exercised (tests/test_cli_options.py has
those); the commands that the README's runnable blocks hold are also run for real by
tests/test_readme_commands.py.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

import pytest
import tyro
import tyro.extras

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL_STOP = {"|", "||", "&&", ";", "&", ">", ">>", "2>", "2>&1"}


def documented_commands() -> list[tuple[str, int, list[str]]]:
    """(file, line, argv after ``cogrnav``) of every cogrnav command in a fenced code block."""
    out: list[tuple[str, int, list[str]]] = []
    for path in DOCS:
        in_block, buf, start = False, "", 0
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if line.lstrip().startswith("```"):
                in_block, buf = not in_block, ""
                continue
            if not in_block:
                continue
            text = (buf + " " + line.strip()) if buf else line.strip()
            if not buf:
                start = i
            if text.endswith("\\"):
                buf = text[:-1]
                continue
            buf = ""
            m = re.match(r"^(?:\S*/)?cogrnav\s+(.*)$", text)
            if not m:
                continue
            toks = shlex.split(m.group(1), comments=True)
            for j, t in enumerate(toks):
                if t in SHELL_STOP or t.startswith((">", "2>")):
                    toks = toks[:j]
                    break
            out.append((path.relative_to(ROOT).as_posix(), start, toks))
    return out


COMMANDS = documented_commands()


class _Parsed(Exception):
    """Raised in place of running a verb once its flags have parsed."""


def test_the_docs_print_commands_of_every_kind() -> None:
    verbs = {argv[0] for _, _, argv in COMMANDS if argv}
    # The extraction works: the main verbs are all found (a broken regex would find none).
    assert {"bake", "run", "train", "eval", "detector", "study", "commonsense"} <= verbs
    assert len(COMMANDS) > 50


@pytest.mark.parametrize(
    ("where", "line", "argv"), COMMANDS, ids=[f"{f}:{n}" for f, n, _ in COMMANDS]
)
def test_documented_command_parses(
    where: str, line: int, argv: list[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from cogrnav.cli import main

    real_cli, real_sub = tyro.cli, tyro.extras.subcommand_cli_from_dict

    def parsed_cli(*a: Any, **k: Any) -> Any:
        raise _Parsed(real_cli(*a, **k))

    def parsed_sub(*a: Any, **k: Any) -> Any:
        raise _Parsed(real_sub(*a, **k))

    monkeypatch.setattr(tyro, "cli", parsed_cli)
    monkeypatch.setattr(tyro.extras, "subcommand_cli_from_dict", parsed_sub)
    try:
        rc = main(argv)
    except _Parsed:
        return
    pytest.fail(f"{where}:{line}: `cogrnav {shlex.join(argv)}` did not parse (exit {rc})")
