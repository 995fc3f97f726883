"""When an image counts as taken with the arm still: the TCP speed limit and the time window.

The limits :mod:`handeye_cli.core.timesync` applies when it matches images to a pose log
by time, in a module of their own so that the pose options (``--max-speed``) are built
without loading the matching itself.
"""

from __future__ import annotations

import math

from handeye_cli.core.records import record

#: Default speed limit for images: 5 mm/s and 1 deg/s.
DEFAULT_MAX_LINEAR_M_S = 0.005
DEFAULT_MAX_ANGULAR_RAD_S = math.radians(1.0)
#: Default half-width of the time window around an image in which the arm must be still:
#: exposure plus the jitter of the capture host's time stamp.
DEFAULT_WINDOW_S = 0.02
#: The widest such half-window taken: a robot that pauses for images pauses seconds, not minutes.
MAX_WINDOW_S = 10.0


@record
class SpeedLimit:
    """Images are used only where the TCP moves no faster than this.

    Attributes
    ----------
    linear_m_s : translation speed limit, m/s (``inf``: no limit).
    angular_rad_s : rotation speed limit, rad/s (``inf``: no limit).
    """

    linear_m_s: float = DEFAULT_MAX_LINEAR_M_S
    angular_rad_s: float = DEFAULT_MAX_ANGULAR_RAD_S

    def describe(self) -> str:
        if math.isinf(self.linear_m_s) and math.isinf(self.angular_rad_s):
            return "no limit"
        return f"{self.linear_m_s * 1000:g} mm/s, {math.degrees(self.angular_rad_s):g} deg/s"
