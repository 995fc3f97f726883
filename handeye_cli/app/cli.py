"""The ``handeye`` command line (click only: parse options, call the library, print).

One module per sub-command in :mod:`handeye_cli.app`. Errors the user can cause become
one line on stderr: exit status 1 for bad data, 2 for bad usage; never a traceback.
Ctrl-C stops at once with exit status 130 ("interrupted"). ``HANDEYE_DEBUG=1`` (or
``true``, ``yes``) shows the traceback of an internal error and OpenCV's own log lines.
"""

from __future__ import annotations

import gc
import importlib
import os
import signal
import sys
import threading
from typing import Any

import click

from handeye_cli._version import __version__

# One BLAS thread in the command's process, set before numpy loads (a command's module loads it):
# handeye's matrices are small, and OpenBLAS's idle threads spin on the cores the detection
# threads need (benchmarks/RESULTS.md: the whole solve's CPU 25% lower, wall no higher, on
# 2 cores). A value the user set is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: Exit status after Ctrl-C (128 + SIGINT), as ``handeye capture`` and shells use.
INTERRUPTED = 130
#: Options of ``handeye capture-plan`` that a user may give ``handeye capture`` by mistake: the
#: error then names the command they belong to.
PLAN_ONLY_OPTIONS = ("--execute", "--yes", "--skip-refused", "--joint-speed-deg-s", "--joint-acceleration-deg-s2",
                     "--max-joint-move-deg")


#: The sub-commands: name -> the module of :mod:`handeye_cli.app` that defines it (as a click
#: command of the same name, ``-`` as ``_``). A module is imported only when its command runs
#: (or ``--help`` lists the commands), so that a command loads only the libraries it uses.
COMMANDS = {name: name.replace("-", "_") for name in (
    "board", "cameras", "capture", "capture-plan", "export", "intrinsics", "plan", "simulate", "solve", "verify")}
#: The sub-commands that hold a robot or a camera (a capture with its live view, a planned
#: capture, the camera list): they run with the cyclic garbage collector and end as Python
#: ends, letting the drivers close their devices. The others read and write files, and
#: :func:`run` runs them without the collector and ends their process at once.
DEVICE_COMMANDS = ("cameras", "capture", "capture-plan")


class OneLineErrors(click.Group):
    """A click group whose usage errors are one line (``error: ...``, exit 2), like ours.

    click prints a usage error as three lines (usage, hint, message); handeye's rule is
    one line saying what is wrong and what to do. The old spelling ``capture --plan`` is
    run as ``capture-plan`` (:func:`handeye_cli.app.capture_plan.args_of_old_spelling`).
    The commands of :data:`COMMANDS` are imported when they are asked for.
    ``device_command`` says whether the command run is one of :data:`DEVICE_COMMANDS`.
    """

    device_command = False

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*COMMANDS, *self.commands})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in self.commands and cmd_name in COMMANDS:
            module = importlib.import_module(f"handeye_cli.app.{COMMANDS[cmd_name]}")
            self.add_command(getattr(module, COMMANDS[cmd_name]), cmd_name)
        return super().get_command(ctx, cmd_name)

    def resolve_command(self, ctx: click.Context,
                        args: list[str]) -> tuple[str | None, click.Command | None, list[str]]:
        name, command, rest = super().resolve_command(ctx, args)
        if name in DEVICE_COMMANDS:
            self.device_command = True
            if not gc.isenabled():  # off for the start-up (run): on for a command that runs for hours
                gc.freeze()  # what was loaded so far lives as long as the process: never scanned again
                gc.enable()
        return name, command, rest

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        """Parse ``args``; the old spelling ``capture --plan PLAN`` is said to be old, then run as ``capture-plan``."""
        new_args = None
        if "capture" in args and any(arg.startswith("--plan") for arg in args):
            from handeye_cli.app.capture_plan import OLD_SPELLING_NOTE, args_of_old_spelling

            new_args = args_of_old_spelling(args)
        if new_args is not None:
            click.echo(OLD_SPELLING_NOTE, err=True)
            args = new_args
        return super().parse_args(ctx, args)

    def main(self, args: Any = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.UsageError as err:
            where = err.ctx.command_path if err.ctx is not None else "handeye"
            message = err.format_message()
            if (isinstance(err, click.NoSuchOption) and err.ctx is not None and err.ctx.command.name == "capture"
                    and err.option_name in PLAN_ONLY_OPTIONS):
                message = (f"{err.option_name} is an option of a planned capture: handeye capture-plan PLAN.yaml "
                           f"--robot HOST {err.option_name} ...")
                where = "handeye capture-plan"
            from handeye_cli.app.common import one_line

            click.echo(one_line(f"error: {message} (see '{where} --help')"), err=True)
            sys.exit(2)
        except click.ClickException as err:
            err.show()
            sys.exit(err.exit_code)
        except click.exceptions.Abort as err:
            if isinstance(err.__cause__, KeyboardInterrupt):  # click turns Ctrl-C into Abort
                click.echo("interrupted", err=True)
                sys.exit(INTERRUPTED)
            click.echo("error: aborted", err=True)
            sys.exit(1)
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            sys.exit(INTERRUPTED)
        sys.exit(rv if isinstance(rv, int) else 0)


def debug_enabled() -> bool:
    """True when ``HANDEYE_DEBUG`` is 1, true or yes (any case); 0, no, false or empty are off."""
    return os.environ.get("HANDEYE_DEBUG", "").strip().lower() in ("1", "true", "yes")


@click.group(cls=OneLineErrors, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="handeye")
def main() -> None:
    """Hand-eye calibration of a camera against a robot (eye-in-hand or eye-to-hand)."""


def _prepare_process() -> None:
    """Process settings of the command line (not of the Python API).

    OpenCV's own log lines (``[ WARN:0@...]``, ``[ERROR:0@...]``) are silenced unless
    HANDEYE_DEBUG is on or OPENCV_LOG_LEVEL is set: every problem reaches the user as
    handeye's one line. OpenCV reads the variable when it loads; when cv2 is already
    loaded its log level is set directly. Text that the terminal's encoding cannot show
    (a file name that is not UTF-8) is printed as backslash escapes instead of failing.
    """
    if not debug_enabled() and "OPENCV_LOG_LEVEL" not in os.environ:
        os.environ["OPENCV_LOG_LEVEL"] = "SILENT"  # read when OpenCV loads
        cv2 = sys.modules.get("cv2")
        if cv2 is not None:  # already loaded: set it directly
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None:
            try:
                reconfigure(errors="backslashreplace")
            except (ValueError, OSError):  # pragma: no cover - a closed or unusual stream
                pass


def _exit_now(code: int) -> None:
    """Exit with ``code`` at once, also when worker threads are still finishing an image."""
    if threading.active_count() > 1:
        # Python would wait for the detection threads' running images; Ctrl-C must not.
        _end_process(code)
    sys.exit(code)


def run() -> None:
    """Console entry point (``handeye``, ``python -m handeye_cli``): :func:`run_command` as a process.

    Two settings of the process, but in the :data:`DEVICE_COMMANDS`:

    - the cyclic garbage collector is off: reference counting frees handeye's objects, and
      the collector's passes over what the imports allocate cost a 20-image ``handeye solve``
      14-15 ms of ~0.44 s on an idle host, 30-48 ms on a loaded one (a 300-image solve without
      it leaves 669 objects of cyclic garbage at its end; the 1000-image solve's peak memory
      is the same, 158 MB);
    - the process ends at once when the command is done (``os._exit`` after flushing
      stdout and stderr; every file is written and closed by then, io/atomic.py): tearing
      the interpreter down (numpy, OpenCV, the modules' objects) took 34-53 ms of the same
      solve on an idle host, against 5-6 ms (benchmarks/RESULTS.md).

    And in every command, SIGTERM (``kill``, a supervisor, a CI timeout) ends it as Ctrl-C
    does: what was being written is removed or completed (a half-rendered ``simulate``
    folder, a temporary file) and the status is 130. A SIGTERM the parent ignored stays
    ignored; the capture and touch commands handle it in their own loops too.

    An in-process caller (a test) calls :func:`run_command`.
    """
    gc.disable()
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _interrupt)
    try:
        run_command()
    except SystemExit as done:
        if main.device_command:
            raise
        code = done.code
        if code is not None and not isinstance(code, int):  # sys.exit("message"), as Python shows it
            print(code, file=sys.stderr)
            code = 1
        _end_process(code or 0)


def _interrupt(signum: int, frame: object) -> None:
    """SIGTERM's handler in the command-line process: raise what Ctrl-C raises."""
    raise KeyboardInterrupt


def _end_process(code: int) -> None:
    """End the process now with ``code``, stdout and stderr flushed, without Python's teardown."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (ValueError, OSError):  # a closed stream, a reader gone (handeye solve ... | head)
            pass
    os._exit(code)


def run_command() -> None:
    """:func:`main`, but an unexpected error is one line too (exit status 1) and Ctrl-C exits 130 at once.

    Raises SystemExit with the exit status, as :func:`main` in standalone mode.
    """
    _prepare_process()
    try:
        main(standalone_mode=True)
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        _exit_now(INTERRUPTED)
    except SystemExit as done:
        if done.code == INTERRUPTED:
            _exit_now(INTERRUPTED)
        raise
    except Exception as err:  # noqa: BLE001 - last resort so users never see a traceback
        if debug_enabled():
            raise
        from handeye_cli.app.common import one_line

        click.echo(
            one_line(f"internal error: {type(err).__name__}: {err} (rerun with HANDEYE_DEBUG=1 for details and report "
                     "it)"),
            err=True,
        )
        sys.exit(1)
