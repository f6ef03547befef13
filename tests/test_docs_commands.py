"""Every ``gcut3r`` command line in the README and ``docs/`` parses: training verbs compose with
LightningCLI ``--print_config``, the other verbs parse with the console script's parsers (``shards``
with its own). Lines are taken from ```bash blocks (comments dropped, ``\\`` continuations joined,
leading ``VAR=value`` environment settings removed). ``docs/reproducing.md``'s training lines are
composed, more strictly, by ``tests/test_reproducing.py``."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

REPO = Path(__file__).parents[1]
PAGES = [REPO / "README.md", REPO / "recipes" / "README.md", *sorted((REPO / "docs").glob("*.md"))]
LIGHTNING_VERBS = ("fit", "validate", "test")


def bash_lines(page: Path) -> list[list[str]]:
    """argv of every line of the page's ```bash blocks (comments dropped, ``\\`` continuations
    joined, leading ``VAR=value`` settings removed)."""
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", page.read_text(encoding="utf-8"), flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split(" #", 1)[0].strip()
            if not line or line.startswith("#"):
                continue
            argv = shlex.split(line)
            while argv and re.fullmatch(r"[A-Z_][A-Z0-9_]*=\S*", argv[0]):
                argv = argv[1:]
            if argv:
                lines.append(argv)
    return lines


def doc_commands() -> list[tuple[str, list[str]]]:
    """(page, argv) of every ``gcut3r`` line of the pages' ```bash blocks."""
    return [(str(page.relative_to(REPO)), argv) for page in PAGES for argv in bash_lines(page) if argv[0] == "gcut3r"]


COMMANDS = doc_commands()
TRAINING = [(p, c) for p, c in COMMANDS if len(c) > 1 and c[1] in LIGHTNING_VERBS and p != "docs/reproducing.md"]
OTHERS = [(p, c) for p, c in COMMANDS if len(c) > 1 and c[1] not in LIGHTNING_VERBS]


def _id(item: tuple[str, list[str]]) -> str:
    return f"{item[0]}: {' '.join(item[1][1:])}"[:120]


def test_the_pages_have_commands():
    assert len(COMMANDS) >= 40 and {"docs/reconstruct.md", "docs/ablations.md", "docs/training.md"} <= {
        p for p, _ in COMMANDS
    }


@pytest.mark.parametrize("item", TRAINING, ids=[_id(i) for i in TRAINING])
def test_training_lines_compose(item, capsys, monkeypatch):
    from gcut3r.train.cli import run

    monkeypatch.chdir(REPO)
    cmd = item[1]
    if "--help" in cmd or "-h" in cmd:
        args = [cmd[1], "--help"]
    else:
        args = [a for a in cmd[1:] if a not in ("--print_config",)] + ["--print_config"]
    with pytest.raises(SystemExit) as done:
        run(args)
    assert done.value.code in (None, 0), (item, capsys.readouterr().err[-1500:])


@pytest.mark.parametrize("item", OTHERS, ids=[_id(i) for i in OTHERS])
def test_other_lines_parse(item, capsys, monkeypatch):
    from gcut3r.cli import build_parser
    from workflows.cli import add_app_verbs

    monkeypatch.chdir(REPO)
    cmd = item[1]
    if cmd[1] == "shards":
        from datamodules.cli import build_parser as shards_parser

        parser, argv = shards_parser(), cmd[2:]
    else:
        parser, argv = build_parser(app_verbs=add_app_verbs), cmd[1:]
    if "--help" in argv or "-h" in argv:
        with pytest.raises(SystemExit) as done:
            parser.parse_args(argv)
        assert done.value.code == 0
        return
    try:
        args = parser.parse_args(argv)
    except SystemExit as err:
        raise AssertionError(f"{item}: {capsys.readouterr().err[-800:]}") from err
    assert hasattr(args, "func") or cmd[1] == "shards", item
