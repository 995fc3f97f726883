"""The ``handeye`` process: batch commands run without the cyclic garbage collector and end at
once when done; the commands that hold a robot or a camera keep the collector and end as Python ends."""

from __future__ import annotations

import subprocess
import sys

import pytest

from handeye_cli.app.cli import COMMANDS, DEVICE_COMMANDS

PROBE = (
    "import atexit, gc, sys\n"
    "import handeye_cli.app.cli as cli\n"
    "atexit.register(lambda: print('python ended the process'))\n"
    "orig = cli.OneLineErrors.resolve_command\n"
    "def resolve_command(self, ctx, args):\n"
    "    found = orig(self, ctx, args)\n"
    "    print('collector on in', found[0], gc.isenabled())\n"
    "    return found\n"
    "cli.OneLineErrors.resolve_command = resolve_command\n"
    "sys.argv = ['handeye', *sys.argv[1:]]\n"
    "cli.run()\n"
)


def _probe(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("command", ["solve", "verify", "intrinsics", "cameras", "capture", "capture-plan"])
def test_batch_commands_run_without_the_collector_and_end_at_once(command):
    done = _probe(command, "--help")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    device = command in DEVICE_COMMANDS
    assert f"collector on in {command} {device}" in lines
    assert ("python ended the process" in lines) == device  # os._exit skips the interpreter's teardown
    assert "Usage: handeye" in done.stdout  # the help printed before the exit was flushed


def test_the_exit_status_and_the_error_line_survive_the_quick_exit(tmp_path):
    done = _probe("solve", str(tmp_path / "missing"))
    assert done.returncode == 2
    assert done.stderr.startswith("error: ") and done.stderr.count("\n") == 1
    assert "python ended the process" not in done.stdout


def test_device_commands_are_commands():
    assert set(DEVICE_COMMANDS) <= set(COMMANDS)
