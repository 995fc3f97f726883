"""A ROS bag by its name on disk: the bag reader's file suffixes and :func:`is_bag`.

Apart from :mod:`handeye_cli.io.bags` (which re-exports both), so that a command given a
session folder can tell it is not a bag without loading the bag reader (~5 ms, issue 28).
"""

from __future__ import annotations

import os
from pathlib import Path

#: Bag files rosbags reads: ROS 1 bags, ROS 2 SQLite and MCAP storage files.
BAG_SUFFIXES = (".bag", ".db3", ".mcap")


def is_bag(path: str | os.PathLike[str]) -> bool:
    """True for a ``.bag``/``.db3``/``.mcap`` path or a folder holding a ROS 2 ``metadata.yaml``.

    By name: whether the files are readable (regular files, not FIFOs) is for
    :func:`handeye_cli.io.bags.check_bag` to say, naming the file.
    """
    p = Path(path)
    if p.is_dir():
        return os.path.lexists(p / "metadata.yaml")
    return p.suffix.lower() in BAG_SUFFIXES and os.path.lexists(p)
