"""What the touch test is asked to do and how it asks (no OpenCV: the command line's options build these).

:class:`TouchSettings` and :class:`TouchPrompts` are the inputs of
:func:`handeye_cli.capture.touch.run_touch_test`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from handeye_cli.capture.mover import DEFAULT_MAX_JOINT_MOVE_DEG
from handeye_cli.core.records import record

#: Height of the tip above each point, mm.
DEFAULT_HOVER_MM = 10.0
#: Speed of every moveL, mm/s.
DEFAULT_SPEED_MM_S = 50.0
#: Fresh frames of the board taken before the motion (with the arm still).
DEFAULT_FRAMES = 5


@record
class TouchSettings:
    """What the touch test was asked to do.

    Attributes
    ----------
    robot_host : controller address.
    camera_source : the camera, as ``handeye capture`` takes it (``sim:RIG`` the simulated one).
    board_file : the board file.
    points_mm : board points to touch, (x, y, z) mm in the board frame; None for its outer corners and centre.
    hover_mm : height of the tip above each point, along the board's normal, mm.
    tip_mm : the tool tip, (x, y, z) mm in the flange frame; None for the controller's active TCP.
    speed_mm_s : speed of every moveL.
    yes : the first move is not asked for (no terminal needed).
    measure : ask the miss seen at each point, mm.
    frames : fresh frames of the board taken before the motion.
    max_joint_move_deg : refuse a hover pose needing a larger turn of any joint (a flip).
    """

    robot_host: str
    camera_source: str
    board_file: Path
    points_mm: tuple[tuple[float, float, float], ...] | None = None
    hover_mm: float = DEFAULT_HOVER_MM
    tip_mm: tuple[float, float, float] | None = None
    speed_mm_s: float = DEFAULT_SPEED_MM_S
    yes: bool = False
    measure: bool = False
    frames: int = DEFAULT_FRAMES
    max_joint_move_deg: float = DEFAULT_MAX_JOINT_MOVE_DEG


@record
class TouchPrompts:
    """How the touch test asks its user.

    confirm : asked before the first move (the question); False moves nothing. None: not asked.
    wait : at each point, returns when the user is done looking (Enter).
    ask_miss : with ``measure``, the miss the user saw at a point in mm, or None (not measured).
    """

    confirm: Callable[[str], bool] | None
    wait: Callable[[str], None]
    ask_miss: Callable[[str], float | None]
