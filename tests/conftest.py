"""Shared fixtures: seeded random transforms and paths to the shared real data."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest

from handeye_cli.core.geometry import transform_from_pose_rotvec

ROOT = Path(__file__).resolve().parent.parent
SHARED_DATA = ROOT.parent / "shared" / "data"


def random_transform(rng: np.random.Generator, rot_scale: float = 1.0, trans_scale: float = 0.3) -> np.ndarray:
    """A random rigid transform: rotation vector ~ N(0, rot_scale), translation ~ N(0, trans_scale) m."""
    return transform_from_pose_rotvec(np.r_[rng.normal(size=3) * trans_scale, rng.normal(size=3) * rot_scale])


def shared_session(name: str) -> Path:
    """A real session from ../shared/data, or skip when the folder is absent."""
    path = SHARED_DATA / name
    if not (path / "robot.csv").is_file():
        pytest.skip(f"shared data {path} not present (tests read ../shared/data beside the checkout)")
    return path


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261214)


_SESSIONS: dict[tuple, Path] = {}


def make_session(tmp_factory: pytest.TempPathFactory, setup: str = "eye-in-hand", n_poses: int = 10,
                 seed: int = 1, image_size: tuple[int, int] = (960, 720), bad_poses: int = 0,
                 robot_noise_mm: float = 0.1, robot_noise_deg: float = 0.01) -> Path:
    """A rendered session (cached per test run); copy it before changing anything in it."""
    from handeye_cli.pipeline.simulate import SimulateOptions, simulate_session

    key = (setup, n_poses, seed, image_size, bad_poses, robot_noise_mm, robot_noise_deg)
    if key not in _SESSIONS:
        out = tmp_factory.mktemp(f"session-{setup}-{seed}")
        simulate_session(out, SimulateOptions(setup=setup, n_poses=n_poses, seed=seed, image_size=image_size,
                                              bad_poses=bad_poses, robot_noise_mm=robot_noise_mm,
                                              robot_noise_deg=robot_noise_deg))
        _SESSIONS[key] = out
    return _SESSIONS[key]


@pytest.fixture(scope="session")
def eye_in_hand_session(tmp_path_factory) -> Path:
    return make_session(tmp_path_factory, "eye-in-hand", seed=3)


@pytest.fixture(scope="session")
def eye_to_hand_session(tmp_path_factory) -> Path:
    return make_session(tmp_path_factory, "eye-to-hand", seed=4)


def solve_to_file(session: Path, out: Path, setup: str) -> Path:
    """Solve a session folder with the API's defaults and write the result file to ``out``."""
    from handeye_cli.io.board_file import load_board
    from handeye_cli.io.camera_file import load_camera
    from handeye_cli.io.result_file import write_result
    from handeye_cli.pipeline.solve import solve_session

    result = solve_session(session / "images", session / "robot.csv", load_board(session / "board.yaml"),
                           load_camera(session / "camera.yaml"), setup, jobs=2)
    write_result(out, result)
    return out


@pytest.fixture(scope="session")
def solved_eye_in_hand(tmp_path_factory, eye_in_hand_session) -> Path:
    """The result file of the shared eye-in-hand session, solved once (written outside the session)."""
    return solve_to_file(eye_in_hand_session, tmp_path_factory.mktemp("solved") / "handeye.yaml", "eye-in-hand")


@pytest.fixture
def session_copy(tmp_path, eye_in_hand_session) -> Path:
    """A private copy of the eye-in-hand session that a test may change."""
    import shutil

    dst = tmp_path / "session"
    shutil.copytree(eye_in_hand_session, dst, ignore=shutil.ignore_patterns("handeye.yaml"))
    return dst


def load_truth(session: Path) -> dict:
    import yaml

    return yaml.safe_load((session / "ground_truth.yaml").read_text())


def one_line_error(result, prefix: str = "error: ") -> str:
    """The stderr of a CliRunner result, checked to be one line starting ``prefix``, no traceback."""
    text = result.stderr
    assert "Traceback" not in text and "Traceback" not in result.output
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(prefix), text
    return lines[0]


@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """A stop-and-go session recorded by the real ur_rtde client (tests/support/recorded.py)."""
    from tests.support.recorded import make_recorded_session

    return make_recorded_session(tmp_path_factory)


# ------------------------------------------------------------------ the fast subset

#: markers of the tests plain ``pytest`` leaves out (``pytest --full`` runs them; CI does)
FULL_ONLY_MARKERS = ("slow", "browser", "hardware")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--full", action="store_true",
                     help="run the whole suite: slow, browser and hardware tests too (CI and the README do)")


def pytest_configure(config: pytest.Config) -> None:
    """Ctrl-C reaches the tests that press it, however the run was started.

    A shell without job control starts a background command (``pytest ... &``, ``nohup``)
    with SIGINT ignored, and a Python started so installs no KeyboardInterrupt handler: the
    tests that send SIGINT to this process or to a ``handeye`` they start (which inherits
    the ignore) would then fail for no fault of the code (4 did in such a CI run). With
    Python's handler back, commands started from here begin with the default (``exec``
    resets a handled signal, not an ignored one).
    """
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--full") or config.getoption("markexpr"):
        return  # everything, or what -m asks for
    full_only = [any(it.get_closest_marker(m) for m in FULL_ONLY_MARKERS) for it in items]
    keep = [it for it, drop in zip(items, full_only) if not drop]
    dropped = [it for it, drop in zip(items, full_only) if drop]
    if dropped:
        config.hook.pytest_deselected(items=dropped)
        items[:] = keep


def pytest_report_header(config: pytest.Config) -> str:
    if config.getoption("--full"):
        return "handeye: the whole suite (--full)"
    return "handeye: the fast subset; slow, browser and hardware tests run with --full"
