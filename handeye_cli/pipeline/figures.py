"""How a measured figure (pixels, millimetres, degrees) is written into a line for the user.

A figure is printed fixed-point, with a given number of decimals, while it is a size a
real cell produces. A result or intrinsics far off can make a figure of 1e20 px (a
board predicted 10 m off): fixed-point that is a 24-digit number nobody reads, so
beyond :data:`LARGEST_FIXED` a figure is written with a power of ten (``1.48e+20``).
A figure that is not finite (a sum that overflowed, no corner to measure) is written
as :data:`NOT_FINITE`, never ``inf`` or ``nan``.
"""

from __future__ import annotations

import math

#: Figures of this size and beyond are written with a power of ten.
LARGEST_FIXED = 1e6
#: What stands for a figure that is not finite.
NOT_FINITE = "-"


def format_figure(value: float, decimals: int = 3) -> str:
    """``value`` with ``decimals`` decimals; from :data:`LARGEST_FIXED` on ``1.48e+20``; not finite ``-``.

    >>> format_figure(0.4503), format_figure(147678610373400494080.0), format_figure(float("inf"))
    ('0.450', '1.48e+20', '-')
    """
    v = float(value)
    if not math.isfinite(v):
        return NOT_FINITE
    if abs(v) >= LARGEST_FIXED:
        return f"{v:.2e}"  # three significant digits, trailing zeros kept: 3.90e+18, not 3.9e+18
    return f"{v:.{decimals}f}"
