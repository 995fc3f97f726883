"""A filmed session: a frame sequence over a continuous run, matched to its ur_rtde recording.

``handeye solve`` gets every frame (moving ones included), reads the capture times from
the file names, estimates the clock offset itself and keeps only the frames taken while
the arm was still (``--max-speed``). tests/support/video_session.py makes the session
with the RTDE emulator and the real ur_rtde client.
"""

from __future__ import annotations

import math
import time

import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.geometry import transform_difference
from tests.support.recorded import rtde_receive

pytestmark = [pytest.mark.slow, pytest.mark.skipif(rtde_receive is None, reason="ur_rtde is not installed")]


def test_still_frames_of_a_filmed_run_solve_to_the_truth(tmp_path):
    from tests.support.video_session import make_video_session

    video = make_video_session(tmp_path / "film", stations=14, fps=8.0, dwell_s=1.0, move_s=1.0)
    start = time.perf_counter()
    result = CliRunner().invoke(main, [
        "solve", str(video.root / "images"), str(video.recording), "--board", str(video.root / "board.yaml"),
        "--camera", str(video.root / "camera.yaml"), "-o", str(tmp_path / "handeye.yaml"),
        "--image-time-regex", r"frame_(?P<t>[0-9.]+)\.png", "--time-offset", "auto",
    ])
    seconds = time.perf_counter() - start
    assert result.exit_code == 0, result.output + result.stderr
    data = yaml.safe_load((tmp_path / "handeye.yaml").read_text())
    used = len(data["images"]["used"])
    # the still frames are used, the moving ones left out (the dwell ends may go either way)
    assert video.still_frames <= used + len(data["images"].get("skipped", {})) <= video.frames
    assert video.still_frames * 0.9 <= used <= video.frames - 13 * 4  # most of each 1 s move is left out
    assert "taken while the arm moved" in result.output
    import numpy as np

    dt, dr = transform_difference(np.array(data["transform"]["matrix"]), video.cam2gripper)
    assert dt * 1000 < 0.3 and math.degrees(dr) < 0.03, (dt * 1000, math.degrees(dr))
    print(f"{video.frames} frames over {video.seconds:.0f} s, {used} used; solved in {seconds:.1f} s")
