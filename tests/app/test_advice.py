"""Library messages name settings as keywords; the command line shows them as flags."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import click
import pytest

from handeye_cli.app.advice import FLAG_OF, cli_words, flag_of
from handeye_cli.app.cli import main
from handeye_cli.core.errors import Metavar, option

PACKAGE = Path(__file__).resolve().parents[2] / "handeye_cli"
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]+")
#: a whole command line quoted in a message or a file's comment (``handeye capture --resume``,
#: ``pip install --force-reinstall ...``, ``v4l2-ctl --list-devices``): it shows what to type,
#: it does not name a setting; it runs from the program to the next punctuation
COMMAND_LINE = re.compile(r"\b(?:handeye [a-z]+|pip install|v4l2-ctl)\b[^;:()`\n]*")


def test_an_option_reads_as_a_keyword_for_the_api_and_as_a_flag_on_the_command_line():
    text = (f"x, y, z look like millimetres: rerun with {option('pose_units', 'mm')}, "
            f"{option('keep_all')}, {option('robot', Metavar('HOST'))}, {option('cv', 5)}, "
            f"{option('image_time_regex', 'a b')} or {option('check_conventions', False)}")
    assert text == ("x, y, z look like millimetres: rerun with `pose_units='mm'`, `keep_all`, `robot=HOST`, "
                    "`cv=5`, `image_time_regex='a b'` or `check_conventions=False`")
    assert cli_words(text) == ("x, y, z look like millimetres: rerun with --pose-units mm, --keep-all, "
                               "--robot HOST, --cv 5, --image-time-regex 'a b' or --skip-checks")
    with pytest.raises(ValueError):
        option("--pose-units", "mm")


def _flags_of_the_cli() -> set[str]:
    flags: set[str] = set()

    def walk(command: click.Command) -> None:
        for param in command.params:
            flags.update(o for o in (*param.opts, *param.secondary_opts) if o.startswith("-"))
        if isinstance(command, click.Group):  # the sub-commands as click finds them (imported when asked for)
            ctx = click.Context(command)
            for name in command.list_commands(ctx):
                walk(command.get_command(ctx, name))

    walk(main)
    return flags


def _option_calls() -> list[tuple[str, str, object]]:
    """(file:line, keyword, value) of every ``option(...)`` call with a literal keyword."""
    calls = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and getattr(node.func, "id", None) == "option" and node.args
                    and isinstance(node.args[0], ast.Constant)):
                value = node.args[1].value if len(node.args) > 1 and isinstance(node.args[1], ast.Constant) else None
                calls.append((f"{path.relative_to(PACKAGE)}:{node.lineno}", node.args[0].value, value))
    return calls


def test_every_keyword_a_library_message_names_is_a_flag_of_the_command_line():
    flags = _flags_of_the_cli()
    calls = _option_calls()
    assert len(calls) >= 5  # the scan sees the library's messages
    wrong = []
    for where, keyword, value in calls:
        shown = FLAG_OF.get(f"{keyword}={value}", flag_of(keyword))
        if shown.split()[0] not in flags and "--no-" + shown[2:] not in flags:
            wrong.append(f"{where}: {keyword} -> {shown}")
    assert not wrong, "keywords with no flag (add the flag to FLAG_OF in app/advice.py): " + "; ".join(wrong)


def _docstrings(tree: ast.AST) -> set[int]:
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                found.add(id(first.value))
    return found


def test_library_text_names_settings_not_flags():
    """Below app/, a message names a setting with core.errors.option, never as --flag."""
    literals = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.parent.name == "app":
            continue
        tree = ast.parse(path.read_text())
        docs = _docstrings(tree)
        literals += [f"{path.relative_to(PACKAGE)}:{node.lineno}" for node in ast.walk(tree)
                     if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs
                     and FLAG.search(COMMAND_LINE.sub("", node.value))]
    assert not literals, literals


def test_a_quoted_command_line_is_not_a_flag_named_by_the_library():
    assert not FLAG.search(COMMAND_LINE.sub("", "read by `handeye solve` and `handeye capture --resume`"))
    assert not FLAG.search(COMMAND_LINE.sub("", "reinstall it: pip install --force-reinstall 'handeye-cli[ros]'"))
    assert FLAG.search(COMMAND_LINE.sub("", "compare the methods with --method all"))
    assert FLAG.search(COMMAND_LINE.sub("", "run handeye solve; then pass --keep-all"))


def test_a_library_note_reads_with_flags_on_the_command_line_and_keywords_in_the_result_file(tmp_path):
    """pipeline/poses.py names the settings; `handeye solve` prints them as the flags typed."""
    import yaml
    from click.testing import CliRunner

    sample = PACKAGE.parent / "calib_data"
    out = tmp_path / "r.yaml"
    res = CliRunner().invoke(main, ["solve", str(sample), "--time-offset", "0.1", "-o", str(out)])
    assert res.exit_code == 0, res.output
    printed = [line for line in res.output.splitlines() if "has one pose per image" in line]
    assert len(printed) == 1 and printed[0].endswith(": --image-time-regex and --time-offset are not used"), printed
    stored = [n for n in yaml.safe_load(out.read_text())["notes"] if "has one pose per image" in n]
    assert len(stored) == 1 and stored[0].endswith(": `image_time_regex` and `time_offset` are not used"), stored
