"""Are the stated 1-sigmas honest? ``handeye solve`` on many random rendered sessions, its error
over its own stated uncertainty, by session size and by board type.

    python benchmarks/stated_sigma.py [--sessions 60] [--first-seed 0] [--images 6,8,10,15,25]
                                      [--boards charuco,chessboard,circles,asymmetric-circles,aprilgrid]
                                      [--keep DIR]

Each session draws its setup, image count, image size (640x480, 800x600 or 1280x960), robot
noise (0.02-2 mm, 0.005-0.2 deg per axis), bad poses (none in 3 of 5 sessions, else 1-2),
blur (0.6-1.5 px) and sensor noise (2 or 8 grey levels) from its seed, and a board from
``--boards``; it is rendered (``handeye simulate``'s session code) and solved with the
defaults (bad-pose search, refinement with the noise levels estimated, model choice).
For each hand-eye translation axis ``z = error / stated 1-sigma``: if the 1-sigmas are
honest the RMS of z is about 1, and |z| > 3 is 0.3% of the axes. Sessions that state no
1-sigma (the closed form chosen, or too few images detected) are counted apart. Also
counted: images left out as bad poses in sessions that have none (good images lost); and
the median of the translation error's length.

This measures the tool against the truth only it knows on renders; on real sessions the
robot's systematic pose error adds what no render has (benchmarks/real.py).
"""

from __future__ import annotations

import argparse
import random
import shutil
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

from handeye_cli.core.errors import HandEyeError
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import read_robot_csv
from handeye_cli.pipeline.observe import DetectionPass, gather_observations
from handeye_cli.pipeline.simulate import ImageQuality, SimulateOptions, simulate_session
from handeye_cli.pipeline.solve import solve_observations
from handeye_cli.vision.targets import AprilGrid, CharucoBoard, Chessboard, CircleGrid, DictionarySpec

BOARDS = {
    "charuco": CharucoBoard(10, 7, 0.030, 0.022, DictionarySpec(name="DICT_5X5_100")),
    "chessboard": Chessboard(9, 6, 0.030),
    "circles": CircleGrid(7, 7, 0.035),
    "asymmetric-circles": CircleGrid(4, 11, 0.020, "asymmetric"),
    "aprilgrid": AprilGrid(6, 6, 0.030, 0.3),
}


def draw(seed: int, images: list[int], boards: list[str]) -> dict[str, object]:
    """The session's parameters, drawn from its seed."""
    rnd = random.Random(seed)
    return {"board": rnd.choice(boards), "setup": rnd.choice(["eye-in-hand", "eye-to-hand"]),
            "n": rnd.choice(images), "size": rnd.choice([(640, 480), (800, 600), (1280, 960)]),
            "mm": rnd.choice([0.02, 0.1, 0.5, 2.0]), "deg": rnd.choice([0.005, 0.01, 0.05, 0.2]),
            "bad": rnd.choice([0, 0, 0, 1, 2]), "blur": rnd.choice([0.6, 1.0, 1.5]), "noise": rnd.choice([2.0, 8.0])}


def render(folder: Path, seed: int, p: dict[str, object]) -> Path:
    """The session of ``seed`` drawn as ``p`` (:func:`draw`), rendered into ``folder`` unless it is there."""
    out = folder / f"session-{seed}"
    if not (out / "ground_truth.yaml").is_file():
        simulate_session(out, SimulateOptions(
            setup=str(p["setup"]), n_poses=int(p["n"]), seed=seed, image_size=p["size"],  # type: ignore[arg-type]
            robot_noise_mm=float(p["mm"]), robot_noise_deg=float(p["deg"]), bad_poses=int(p["bad"]),  # type: ignore[arg-type]
            quality=ImageQuality(float(p["blur"]), float(p["noise"]))),  # type: ignore[arg-type]
            board=BOARDS[str(p["board"])], jobs=0)
    return out


def run(folder: Path, seed: int, p: dict[str, object]) -> dict[str, object]:
    """Render and solve one session; its z per axis, or why it states none."""
    out = render(folder, seed, p)
    truth = yaml.safe_load((out / "ground_truth.yaml").read_text())
    try:
        obs = gather_observations(out / "images", read_robot_csv(out / "robot.csv"), load_board(out / "board.yaml"),
                                  load_camera(out / "camera.yaml"), str(p["setup"]), DetectionPass())
        result = solve_observations(obs)
    except HandEyeError as err:
        return {"refused": str(err).splitlines()[0][:100]}
    lost = len(result.outliers) if not truth.get("bad_poses") else 0
    if result.transform_sigma is None:
        return {"no_sigma": result.method, "lost": lost}
    err_mm = (result.transform[:3, 3] - np.array(truth["transform"]["matrix"])[:3, 3]) * 1000.0
    return {"z": err_mm / (result.transform_sigma[:3] * 1000.0), "n": len(result.images_used), "lost": lost,
            "err_mm": float(np.linalg.norm(err_mm))}


def size_bucket(n: int) -> str:
    return "3-6 images" if n <= 6 else "7-10 images" if n <= 10 else "11-20 images" if n <= 20 else "21+ images"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", type=int, default=60)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--images", default="6,8,10,15,25", help="image counts to draw from, comma-separated")
    ap.add_argument("--boards", default=",".join(BOARDS), help=f"boards to draw from: {', '.join(BOARDS)}")
    ap.add_argument("--keep", type=Path, help="keep (and reuse) the rendered sessions in this folder")
    args = ap.parse_args()
    images = [int(v) for v in args.images.split(",")]
    boards = args.boards.split(",")
    unknown = [b for b in boards if b not in BOARDS]
    if unknown:
        raise SystemExit(f"unknown boards {unknown}: choose from {', '.join(BOARDS)}")
    folder = args.keep or Path(tempfile.mkdtemp(prefix="handeye-sigma-"))
    folder.mkdir(parents=True, exist_ok=True)
    groups: dict[str, list[np.ndarray]] = defaultdict(list)
    errors: dict[str, list[float]] = defaultdict(list)
    lost = no_sigma = refused = 0
    for seed in range(args.first_seed, args.first_seed + args.sessions):
        p = draw(seed, images, boards)
        fig = run(folder, seed, p)
        lost += int(fig.get("lost", 0))  # type: ignore[call-overload]
        if "refused" in fig:
            refused += 1
            print(f"seed {seed}: refused: {fig['refused']}", flush=True)
            continue
        if "no_sigma" in fig:
            no_sigma += 1
            continue
        z = np.asarray(fig["z"])
        for key in ("all", size_bucket(int(fig["n"])), str(p["board"])):  # type: ignore[call-overload]
            groups[key].append(z)
            errors[key].append(float(fig["err_mm"]))  # type: ignore[arg-type]
        if args.keep is None:
            shutil.rmtree(folder / f"session-{seed}", ignore_errors=True)
    print(f"\n{args.sessions} sessions (seeds {args.first_seed}-{args.first_seed + args.sessions - 1}); "
          f"{refused} refused, {no_sigma} without a 1-sigma; good images left out as bad poses: {lost}")
    print("| sessions | count | RMS of z | z axis RMS | abs(z) > 2 (4.6%) | abs(z) > 3 (0.3%) | median error |")
    print("|---|---|---|---|---|---|---|")
    for key in ["all", "3-6 images", "7-10 images", "11-20 images", "21+ images", *BOARDS]:
        if key not in groups:
            continue
        z = np.array(groups[key])
        print(f"| {key} | {len(z)} | {np.sqrt(np.mean(z**2)):.2f} | {np.sqrt(np.mean(z[:, 2] ** 2)):.2f} | "
              f"{np.mean(np.abs(z) > 2) * 100:.1f}% | {np.mean(np.abs(z) > 3) * 100:.1f}% | "
              f"{np.median(errors[key]):.3f} mm |")
    if args.keep is None:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
