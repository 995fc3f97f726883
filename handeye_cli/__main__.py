"""``python -m handeye_cli``: the ``handeye`` command."""

from handeye_cli.app.cli import run

run()
