"""Real sessions: held-out prediction of every model and method, on the same detections.

    python benchmarks/real.py [--data ../shared/data] [--folds 5] [--record]

For every session folder in ``--data`` (images/, robot.csv, board.yaml, camera.yaml,
README.md naming its setup) the images are detected once; then for the default solve,
each candidate model of :mod:`handeye_cli.pipeline.model_choice`, and each of OpenCV's
closed-form methods, K-fold cross-validation solves on (K-1)/K of the images and predicts
the held-out fold (its corners through the robot poses, the fold's transform, board pose
and intrinsics): the RMS of that prediction over every corner, in pixels. The default is
cross-validated as it runs, so its own model choice happens inside each fold (nested),
on images it has not seen. Also printed: the board consistency of the solve on all
images (RMS distance of each image's implied board pose from the mean, mm and deg).
``--record`` appends the table to benchmarks/RESULTS.md with the commit.
"""

from __future__ import annotations

import argparse
import subprocess
import time
from dataclasses import replace
from pathlib import Path

from handeye_cli.core.errors import HandEyeError
from handeye_cli.core.model import OPENCV_METHODS
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.session import SessionPaths
from handeye_cli.pipeline import model_choice
from handeye_cli.pipeline.observe import observe_session, subset_observations
from handeye_cli.pipeline.solve import SolveOptions, solve_observations
from handeye_cli.pipeline.verify import cross_validate


def setup_of(session: Path) -> str:
    text = (session / "README.md").read_text().lower() if (session / "README.md").is_file() else ""
    return "eye-to-hand" if "eye-to-hand" in text.split("setup", 1)[-1][:80] else "eye-in-hand"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parent.parent.parent / "shared" / "data")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--record", action="store_true")
    args = ap.parse_args()
    rows: list[tuple[str, str, str, float, float, float, float]] = []
    for session in sorted(p for p in args.data.iterdir() if (p / "robot.csv").is_file()):
        setup = setup_of(session)
        try:
            board = load_board(session / "board.yaml")
        except HandEyeError as err:
            print(f"{session.name}: skipped ({err})")
            continue
        start = time.perf_counter()
        obs = observe_session(SessionPaths(session / "images", session / "robot.csv"), board,
                              load_camera(session / "camera.yaml"), setup, jobs=2)
        default = solve_observations(obs)
        used = subset_observations(obs, [obs.images.index(n) for n in default.images_used])
        base = SolveOptions(keep_all=True, check_conventions=False)
        candidates: list[tuple[str, object]] = [("default", replace(SolveOptions(), keep_all=True))]
        candidates += [(f"model {m}", model_choice.options_for(m, base)) for m in model_choice.MODELS]
        candidates += [(f"opencv {m}", replace(base, method=m, refine=False, choose_model=False))
                       for m in OPENCV_METHODS]
        print(f"{session.name} ({setup}, {len(used.images)} of {len(obs.images)} images; default chose "
              f"{default.model_choice.get('chosen', '-')})")
        for name, opts in candidates:
            try:
                cv = cross_validate(used, min(args.folds, len(used.images)),
                                    solve=lambda o, opts=opts: solve_observations(o, opts))  # type: ignore[misc]
                fit = solve_observations(used, opts).summary_figures()  # type: ignore[arg-type]
            except HandEyeError as err:
                print(f"  {name:22s} failed: {err}")
                continue
            rows.append((session.name, setup, name, cv.rms_px, cv.in_sample_rms_px,
                         fit["target_scatter_translation_mm"], fit["target_scatter_rotation_deg"]))
            print(f"  {name:22s} held-out {cv.rms_px:7.3f} px  in-sample {cv.in_sample_rms_px:7.3f} px  "
                  f"board {fit['target_scatter_translation_mm']:7.3f} mm {fit['target_scatter_rotation_deg']:7.4f} deg",
                  flush=True)
        best_other = min(r[3] for r in rows if r[0] == session.name and not r[2].startswith(("default", "model")))
        dflt = next(r[3] for r in rows if r[0] == session.name and r[2] == "default")
        print(f"  default / best closed form or OpenCV method: {dflt / best_other:.3f}   "
              f"({time.perf_counter() - start:.0f} s)")
    if args.record:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).parent).stdout.strip()
        lines = [f"\n## Real sessions: held-out prediction ({commit})\n",
                 f"    python benchmarks/real.py --folds {args.folds}\n",
                 "| session | model or method | held-out px | in-sample px | board mm | board deg |",
                 "|---|---|---|---|---|---|"]
        lines += [f"| {s} | {n} | {h:.3f} | {i:.3f} | {bm:.3f} | {bd:.4f} |" for s, _, n, h, i, bm, bd in rows]
        with Path(__file__).with_name("RESULTS.md").open("a") as fh:
            fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
