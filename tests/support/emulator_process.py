"""Run the RTDE emulator as a separate process for a test.

The emulator must not run inside the test process: the ``ur_rtde`` constructors hold
the GIL while they wait for the controller, so an emulator thread would never answer.

Example
-------
::

    host = free_loopback_host()
    with running_emulator({"stations": [{"pose": [0.4, 0, 0.3, 0, 3.1, 0], "dwell_s": 2}]},
                          host, time_scale=2.0) as emulator:
        receiver = rtde_receive.RTDEReceiveInterface(host, 125.0, ["timestamp"])
        ...
        receiver.disconnect()

Control mode (the dashboard and script servers listen on the same host, so
:func:`free_loopback_host` checks ports 29999 and 30003 too)::

    with running_emulator({"control": {"auto_unlock_s": 2.0}}, host, time_scale=4.0):
        control = rtde_control.RTDEControlInterface(host)
        control.moveJ([0.0, -1.56, 2.06, -2.07, -1.57, 0.0], 1.0, 2.0)
        control.disconnect()
"""

from __future__ import annotations

import json
import os
import queue
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

EMULATOR_SCRIPT = Path(__file__).with_name("rtde_emulator.py")
RTDE_PORT = 30004
#: the dashboard and script servers of control mode (fixed: ur_rtde's control interface
#: always connects to these)
DASHBOARD_PORT, SCRIPT_PORT = 29999, 30003


class EmulatorStartError(RuntimeError):
    """The emulator process did not report READY; the message holds its log."""


@dataclass
class EmulatorHandle:
    """A running emulator process.

    Attributes
    ----------
    host : str
        Loopback address it listens on.
    port : int
        Port it listens on (30004 unless overridden).
    process : subprocess.Popen
        The process; ``process.returncode`` after it exited.
    trajectory_path : Path
        The trajectory JSON file it replays.
    log_path : Path
        Its stderr (one line per protocol event).
    journal_path : Path or None
        Control mode: the journal of every command the arm received (:meth:`commands`).
    """

    host: str
    port: int
    process: subprocess.Popen
    trajectory_path: Path
    log_path: Path
    _stdout_lines: list[str] = field(default_factory=list)
    journal_path: Path | None = None

    def commands(self, name: str | None = None) -> list[dict]:
        """Every command the controlled arm received so far, oldest first (``name``: only those).

        One dict per command, as ``controller.command_entry`` describes: ``command`` (its
        name, e.g. ``"moveJ"``), ``t`` (controller time), ``program_running``, the raw
        ``package`` and the decoded arguments (``q``, ``pose``, ``qnear``, ``speed``,
        ``acceleration``, ``deceleration``, ``asynchronous``, ...). A line still being
        written is left out.
        """
        if self.journal_path is None:
            raise RuntimeError("no command journal: the emulator is not in control mode")
        try:
            text = self.journal_path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return []
        entries = [json.loads(line) for line in text.split("\n")[:-1]]  # the last piece has no newline yet
        return [e for e in entries if name is None or e["command"] == name]

    def freeze(self) -> None:
        """Stop the emulator process (SIGSTOP): a controller that hangs, its sockets open."""
        os.kill(self.process.pid, signal.SIGSTOP)

    def thaw(self) -> None:
        """Let a frozen emulator go on (SIGCONT)."""
        if self.process.poll() is None:
            os.kill(self.process.pid, signal.SIGCONT)

    def log_text(self) -> str:
        """Everything the emulator wrote to stderr so far."""
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    def wait_for_log(self, text: str, timeout_s: float = 5.0) -> bool:
        """Wait until ``text`` appears in the log; return whether it did."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.log_text():
                return True
            time.sleep(0.02)
        return text in self.log_text()

    def wait(self, timeout_s: float) -> int | None:
        """Wait for the process to exit; return its exit status, None on timeout."""
        try:
            return self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None


def _option_flags(options: Mapping[str, object]) -> list[str]:
    """Turn keyword options into emulator flags: ``die_after=2`` -> ``--die-after 2``."""
    flags: list[str] = []
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        if value is True:
            flags.append(flag)
        elif value is False or value is None:
            continue
        else:
            flags.extend([flag, str(value)])
    return flags


@contextmanager
def running_emulator(trajectory: Mapping[str, object], host: str, *,
                     ready_timeout_s: float = 10.0, workdir: Path | None = None,
                     **options: object) -> Iterator[EmulatorHandle]:
    """Start the emulator replaying ``trajectory`` on ``host``; always stop and reap it.

    Parameters
    ----------
    trajectory : mapping
        Trajectory description (see ``rtde_emulator``): stations to replay, or a
        ``"control"`` object for an arm driven by ``rtde_control.RTDEControlInterface``;
        written to a JSON file.
    host : str
        Loopback address, e.g. from :func:`free_loopback_host`.
    ready_timeout_s : float
        How long to wait for the ``READY`` line.
    workdir : Path, optional
        Where to write the trajectory and log files (kept). Default: a temporary
        directory removed afterwards.
    **options
        Emulator command-line options by keyword: ``time_scale=4``,
        ``refuse_start=True``, ``die_after=1.5``, ``die_mode="hang"``, ``at_end="exit"``,
        ``clock_origin="launch"``, ``controller_version="3.15.0.0"``, ``port=...``,
        ``freeze_on_command=5`` (control mode). In control mode the emulator always keeps
        a command journal (:meth:`EmulatorHandle.commands`).

    Yields
    ------
    EmulatorHandle

    Raises
    ------
    EmulatorStartError
        If the process exits or stays silent before printing ``READY``.
    """
    own_dir = workdir is None
    directory = Path(tempfile.mkdtemp(prefix="rtde_emulator_")) if own_dir else Path(workdir)
    trajectory_path = directory / "trajectory.json"
    log_path = directory / "emulator.log"
    trajectory_path.write_text(json.dumps(trajectory, indent=1), encoding="utf-8")
    journal_path = directory / "commands.jsonl" if "control" in trajectory else None
    command = [sys.executable, str(EMULATOR_SCRIPT), "--host", host,
               "--trajectory", str(trajectory_path), *_option_flags(options)]
    if journal_path is not None:
        command += ["--journal", str(journal_path)]
    log_file = open(log_path, "w", encoding="utf-8")
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=log_file,
                               stdin=subprocess.DEVNULL, text=True)
    lines: queue.Queue[str | None] = queue.Queue()

    def drain_stdout() -> None:  # keeps the pipe from filling, after READY too
        if process.stdout is not None:  # always set with stdout=PIPE
            for line in process.stdout:
                lines.put(line)
        lines.put(None)

    reader = threading.Thread(target=drain_stdout, name="rtde-emulator-stdout", daemon=True)
    reader.start()
    handle: EmulatorHandle | None = None
    try:
        deadline = time.monotonic() + ready_timeout_s
        seen: list[str] = []
        while handle is None:
            remaining = deadline - time.monotonic()
            try:
                line = lines.get(timeout=max(remaining, 0.0)) if remaining > 0 else None
            except queue.Empty:
                line = None
            if line is None:
                process.kill()
                process.wait()
                log_file.flush()
                raise EmulatorStartError(
                    f"RTDE emulator on {host} did not print READY within {ready_timeout_s} s "
                    f"(exit status {process.returncode}); stdout: {''.join(seen)!r}; "
                    f"log:\n{log_path.read_text(encoding='utf-8', errors='replace')}")
            seen.append(line)
            if line.startswith("READY "):
                address = line.split()[1]
                port = int(address.rsplit(":", 1)[1])
                handle = EmulatorHandle(host, port, process, trajectory_path, log_path, seen, journal_path)
        yield handle
    finally:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGCONT)  # a frozen emulator (SIGSTOP) handles SIGTERM only then
            process.terminate()
            try:
                process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        reader.join(timeout=2.0)
        if process.stdout is not None:
            process.stdout.close()
        log_file.close()
        if own_dir:
            shutil.rmtree(directory, ignore_errors=True)


def _port_free(host: str, port: int) -> bool:
    probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        probe.bind((host, port))
    except OSError:
        return False
    finally:
        probe.close()
    return True


def free_loopback_host(port: int = RTDE_PORT, first: int = 2, last: int = 254,
                       rng: random.Random | None = None,
                       extra_ports: Sequence[int] = (DASHBOARD_PORT, SCRIPT_PORT)) -> str:
    """Pick an address 127.0.0.N where nobody listens on or lingers on ``port`` and ``extra_ports``.

    Tries N in ``first..last`` starting at a random offset, so concurrent test runs
    rarely collide. Binding without SO_REUSEADDR also skips addresses with
    connections still in TIME_WAIT. ``extra_ports`` defaults to the dashboard (29999)
    and script (30003) ports the emulator's control mode listens on as well.

    Raises
    ------
    RuntimeError
        If every address in the range is taken.
    """
    ports = [port, *extra_ports]
    numbers = list(range(first, last + 1))
    offset = (rng or random.Random()).randrange(len(numbers))
    for number in numbers[offset:] + numbers[:offset]:
        host = f"127.0.0.{number}"
        if all(_port_free(host, p) for p in ports):
            return host
    raise RuntimeError(f"no free loopback address 127.0.0.{first}..{last} for ports {ports}")
