"""Does ``handeye solve`` see a board file of another size than the printed board? Random rendered
sessions, solved with the right size and with every length of the board file too large by a factor.

    python benchmarks/board_scale.py [--sessions 200] [--first-seed 0] [--factor 1.03]
                                     [--images 6,8,10,15,25] [--keep DIR]

The sessions are :mod:`stated_sigma`'s (its ``draw`` and ``render``: both setups, five boards,
640x480 to 1280x960, robot noise 0.02-2 mm / 0.005-0.2 deg, bad poses, blur, sensor noise); with
``--keep`` the same folder serves both scripts. A board file whose lengths are the printed
board's times ``factor`` gives board poses whose translations are ``factor`` times too long
(the corners and their rotation unchanged: PnP is scale-equivariant), so the second solve takes
the first's observations with the board points and the translations scaled, as reading that
board file would make them. Printed, for the right size: the check's z (the translation scale
error over its jackknife 1-sigma, :func:`handeye_cli.core.diagnostics.translation_scale_error`)
and how many sessions it warned; for the wrong one: how many it warned, by image count, and the
answer's error over its stated 1-sigma in the sessions it warned and those it did not.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stated_sigma import BOARDS, draw, render  # noqa: E402  (a sibling script)

from handeye_cli.core.diagnostics import translation_scale_error  # noqa: E402
from handeye_cli.core.errors import HandEyeError  # noqa: E402
from handeye_cli.io.board_file import load_board  # noqa: E402
from handeye_cli.io.camera_file import load_camera  # noqa: E402
from handeye_cli.io.poses import read_robot_csv  # noqa: E402
from handeye_cli.pipeline.observe import DetectionPass, gather_observations  # noqa: E402
from handeye_cli.pipeline.solve import solve_observations  # noqa: E402

WARNING = "board poses' translations"


def bucket(n: int) -> str:
    return "6-10 images" if n <= 10 else "11-20 images" if n <= 20 else "21+ images"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", type=int, default=200)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--factor", type=float, default=1.03, help="the board file's lengths over the printed board's")
    ap.add_argument("--images", default="6,8,10,15,25", help="image counts to draw from, comma-separated")
    ap.add_argument("--keep", type=Path, help="keep (and reuse) the rendered sessions in this folder")
    args = ap.parse_args()
    images = [int(v) for v in args.images.split(",")]
    folder = args.keep or Path(tempfile.mkdtemp(prefix="handeye-scale-"))
    folder.mkdir(parents=True, exist_ok=True)
    z_right: list[float] = []
    warned_right = skipped = 0
    wrong: dict[str, list[bool]] = defaultdict(list)
    z_answer: dict[bool, list[float]] = defaultdict(list)  # warned -> the answer's |error| / 1-sigma, worst axis
    for seed in range(args.first_seed, args.first_seed + args.sessions):
        p = draw(seed, images, list(BOARDS))
        out = render(folder, seed, p)
        truth = np.array(yaml.safe_load((out / "ground_truth.yaml").read_text())["transform"]["matrix"])
        try:
            obs = gather_observations(out / "images", read_robot_csv(out / "robot.csv"), load_board(out / "board.yaml"),
                                      load_camera(out / "camera.yaml"), str(p["setup"]), DetectionPass())
            right = solve_observations(obs)
            f = args.factor
            scaled_poses = obs.target2cam.copy()
            scaled_poses[:, :3, 3] *= f
            scaled = replace(obs, target2cam=scaled_poses,
                             detections=[replace(d, object_points=d.object_points * f) for d in obs.detections])
            wrong_answer = solve_observations(scaled)
        except HandEyeError:
            skipped += 1
            continue
        used = [obs.images.index(name) for name in right.images_used]
        e, sigma = translation_scale_error(obs.hand2world[used], right.transform, obs.target2cam[used])
        if not np.isfinite(e):
            skipped += 1
            continue
        z_right.append(e / sigma)
        warned_right += any(WARNING in w for w in right.warnings)
        warned = any(WARNING in w for w in wrong_answer.warnings)
        wrong["all"].append(warned)
        wrong[bucket(len(used))].append(warned)
        if wrong_answer.transform_sigma is not None:
            err = np.abs(wrong_answer.transform[:3, 3] - truth[:3, 3]) / wrong_answer.transform_sigma[:3]
            z_answer[warned].append(float(err.max()))
        if args.keep is None:
            shutil.rmtree(out, ignore_errors=True)
    z = np.array(z_right)
    print(f"\n{args.sessions} sessions (seeds {args.first_seed}-{args.first_seed + args.sessions - 1}); "
          f"{skipped} refused or with fewer than 6 images or no scale to check")
    print(f"right size: {len(z)} sessions, RMS of z {np.sqrt(np.mean(z**2)):.2f}, max |z| {np.max(np.abs(z)):.1f}, "
          f"warned {warned_right}")
    print(f"board file x{args.factor:g}:")
    print("| sessions | count | warned |")
    print("|---|---|---|")
    for key in ("all", "6-10 images", "11-20 images", "21+ images"):
        if wrong[key]:
            print(f"| {key} | {len(wrong[key])} | {sum(wrong[key])} |")
    for warned in (True, False):
        if z_answer[warned]:
            print(f"answer's worst |error| / 1-sigma where {'warned' if warned else 'not warned'}: median "
                  f"{np.median(z_answer[warned]):.1f} ({len(z_answer[warned])} sessions)")
    if args.keep is None:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
