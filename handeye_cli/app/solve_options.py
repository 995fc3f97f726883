"""``handeye solve``'s options of how to solve: one click decorator that builds a SolveOptions.

:func:`solve_options` adds the options below and hands the command one ``options``
argument (a :class:`~handeye_cli.pipeline.solve.SolveOptions`; its ``method`` is set by
the command)::

    --keep-all  --no-refine  --refine-intrinsics [focal|pinhole|all]  --fixed-intrinsics
    --robot-sigma-mm MM  --robot-sigma-deg DEG  --skip-checks
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import click

from handeye_cli.app.common import FiniteFloat, handle_errors
from handeye_cli.app.pose_options import add_options
from handeye_cli.core.errors import UsageError
from handeye_cli.pipeline.solve import SolveOptions

F = TypeVar("F", bound=Callable[..., Any])

_OPTIONS = [
    click.option("--keep-all", is_flag=True, help="Keep every image: no search for bad poses."),
    click.option("--no-refine", is_flag=True, help="Write the closed-form result without refining it."),
    click.option(
        "--refine-intrinsics", type=click.Choice(("focal", "pinhole", "all")), is_flag=False, flag_value="all",
        default=None,
        help="Also refine the intrinsics: focal (fx, fy), pinhole (fx, fy, cx, cy) or all "
        "(with the distortion; the default when no value is given).",
    ),
    click.option(
        "--fixed-intrinsics", is_flag=True,
        help="Never change the camera file's intrinsics (by default fx, fy are refined when the robot "
        "motions say they are off by more than 3 sigma and 0.05%, with a warning).",
    ),
    click.option(
        "--robot-sigma-mm", type=FiniteFloat(1e-6, unit="mm"),
        help="Robot position error, 1-sigma per axis, for the refinement (default: estimated from the data).",
    ),
    click.option(
        "--robot-sigma-deg", type=FiniteFloat(1e-7, unit="deg"),
        help="Robot orientation error, 1-sigma per axis (default: estimated from the data).",
    ),
    click.option("--skip-checks", is_flag=True, help="Do not refuse data that fit a convention mistake far better."),
]


def solve_options(func: F) -> F:
    """Click decorator: add the solve options; pass ``options=SolveOptions(...)``.

    Raises
    ------
    UsageError
        ``--refine-intrinsics`` with ``--fixed-intrinsics``.
    """

    @functools.wraps(func)
    @handle_errors
    def wrapper(*args: Any, keep_all: bool, no_refine: bool, refine_intrinsics: str | None, fixed_intrinsics: bool,
                robot_sigma_mm: float | None, robot_sigma_deg: float | None, skip_checks: bool, **kwargs: Any) -> Any:
        if refine_intrinsics is not None and fixed_intrinsics:
            raise UsageError(
                f"--refine-intrinsics {refine_intrinsics} and --fixed-intrinsics contradict each other: "
                "give one of them"
            )
        options = SolveOptions(
            keep_all=keep_all, refine=not no_refine, refine_intrinsics=refine_intrinsics or False,
            robot_sigma_mm=robot_sigma_mm, robot_sigma_deg=robot_sigma_deg, check_conventions=not skip_checks,
            check_focal_length=not fixed_intrinsics,
        )
        return func(*args, options=options, **kwargs)

    return add_options(wrapper, _OPTIONS)
