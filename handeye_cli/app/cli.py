"""The ``handeye`` command line (click only: parse options, call the library, print).

One module per sub-command in :mod:`handeye_cli.app`. Errors the user can cause become
one line on stderr: exit status 1 for bad data, 2 for bad usage; never a traceback.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import click

from handeye_cli._version import __version__
from handeye_cli.app.board import board
from handeye_cli.app.capture import capture
from handeye_cli.app.export import export
from handeye_cli.app.intrinsics import intrinsics
from handeye_cli.app.simulate import simulate
from handeye_cli.app.solve import solve
from handeye_cli.app.verify import verify


class OneLineErrors(click.Group):
    """A click group whose usage errors are one line (``error: ...``, exit 2), like ours.

    click prints a usage error as three lines (usage, hint, message); handeye's rule is
    one line saying what is wrong and what to do.
    """

    def main(self, args: Any = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.UsageError as err:
            where = err.ctx.command_path if err.ctx is not None else "handeye"
            click.echo(f"error: {err.format_message()} (see '{where} --help')", err=True)
            sys.exit(2)
        except click.ClickException as err:
            err.show()
            sys.exit(err.exit_code)
        except click.exceptions.Abort:
            click.echo("error: aborted", err=True)
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)


@click.group(cls=OneLineErrors, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="handeye")
def main() -> None:
    """Hand-eye calibration of a camera against a robot (eye-in-hand or eye-to-hand)."""


main.add_command(solve)
main.add_command(simulate)
main.add_command(export)
main.add_command(verify)
main.add_command(capture)
main.add_command(board)
main.add_command(intrinsics)


def run() -> None:
    """Console entry point: like :func:`main`, but an unexpected error is one line too."""
    try:
        main(standalone_mode=True)
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        sys.exit(130)
    except Exception as err:  # noqa: BLE001 - last resort so users never see a traceback
        if os.environ.get("HANDEYE_DEBUG"):
            raise
        click.echo(
            f"internal error: {type(err).__name__}: {err} (rerun with HANDEYE_DEBUG=1 for details and report it)",
            err=True,
        )
        sys.exit(1)
