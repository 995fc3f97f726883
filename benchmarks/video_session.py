"""A filmed calibration: every frame of a continuous run, matched to its ur_rtde recording.

    python benchmarks/video_session.py [--seconds 60] [--fps 30] [--size 640x480] [--keep DIR]

The RTDE controller emulator moves through stations (1 s dwell, 1 s moves) while the real
ur_rtde client records; a frame is rendered for every 1/fps of the run
(tests/support/video_session.py). ``handeye solve`` then gets all frames and the
recording, estimates the clock offset, keeps the still frames and solves. Prints the
frame counts, the solve's wall time (a fresh process, imports included) and its error
against the truth.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests.support

from handeye_cli.core.geometry import transform_difference  # noqa: E402
from tests.support.video_session import make_video_session  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--keep", type=Path)
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    stations = max(3, int(round((args.seconds + 1.0) / 2.0)))  # 1 s dwell + 1 s move each
    root = args.keep or Path(tempfile.mkdtemp(prefix="handeye-video-"))
    t0 = time.perf_counter()
    video = make_video_session(root / "film", stations=stations, fps=args.fps, image_size=(w, h), seed=args.seed)
    made = time.perf_counter() - t0
    out = root / "handeye.yaml"
    handeye = str(Path(sys.executable).with_name("handeye"))
    t0 = time.perf_counter()
    proc = subprocess.run([handeye, "solve", str(video.root / "images"), str(video.recording),
                           "--board", str(video.root / "board.yaml"), "--camera", str(video.root / "camera.yaml"),
                           "-o", str(out), "--image-time-regex", r"frame_(?P<t>[0-9.]+)\.png",
                           "--time-offset", "auto"], capture_output=True, text=True)
    solve_s = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    data = yaml.safe_load(out.read_text())
    dt, dr = transform_difference(np.array(data["transform"]["matrix"]), video.cam2gripper)
    print(f"{video.frames} frames ({args.size}, {args.fps:g} fps, {video.seconds:.0f} s, {stations} stations; "
          f"rendered and recorded in {made:.0f} s)")
    print(f"used {len(data['images']['used'])} frames (still frames away from the dwell ends: {video.still_frames})")
    print(f"handeye solve: {solve_s:.1f} s; error {dt * 1000:.3f} mm, {math.degrees(dr):.4f} deg")
    for line in proc.stdout.splitlines():
        if line.startswith("note: clock offset"):
            print(line)


if __name__ == "__main__":
    main()
