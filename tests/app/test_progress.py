"""Long steps say how far they are: a bar on a terminal, counted lines in a log."""

from __future__ import annotations

import io

from handeye_cli.app import common


def test_a_log_gets_counted_lines_only_for_a_long_step(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(common.time, "monotonic", lambda: clock[0])
    err = io.StringIO()
    monkeypatch.setattr(common.sys, "stderr", err)
    report = common.progress_reporter("detecting")
    for done in range(1, 1001):
        clock[0] = done * 0.03  # 30 s for 1000 images
        report(done, 1000)
    lines = err.getvalue().splitlines()
    assert lines[0].startswith("detecting: ") and lines[0].endswith(" images, 10 s")
    assert lines[-1] == "detecting: 1000/1000 images, 30 s"
    assert 3 <= len(lines) <= 4  # at 10 s, 20 s, (30 s) and the end

    err.truncate(0)
    err.seek(0)
    clock[0] = 0.0
    quick = common.progress_reporter("detecting")
    for done in range(1, 21):
        clock[0] = done * 0.05  # 1 s in all
        quick(done, 20)
    assert err.getvalue() == ""  # a short step prints nothing extra


def test_a_terminal_gets_a_bar(monkeypatch):
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    err = Tty()
    monkeypatch.setattr(common.sys, "stderr", err)
    report = common.progress_reporter("detecting")
    report(5, 10)
    report(10, 10)
    assert "\rdetecting [###############...............] 5/10" in err.getvalue()
    assert err.getvalue().endswith("10/10\n")
