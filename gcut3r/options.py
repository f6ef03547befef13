"""Numeric option values, checked in one place: finite and inside their range, or one line.

Every float a user passes (a command-line option, a ``--prior NAME=PATH:key=value`` option, a
field of an options dataclass) goes through :func:`checked_number` where it is parsed, so that
``nan``, ``inf`` and out-of-range values are refused with a :class:`~gcut3r.errors.ConfigError`
naming the option and the valid range, before anything is read or written (``nan`` passes every
``<=`` test, which is how ``--voxel-size nan`` once exported a single point).
"""

from __future__ import annotations

import math

from gcut3r.errors import ConfigError, UserError


def _range_text(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    """``> 0``, ``>= 0``, ``in [0, 100)``, ``in (0, 90)``... (empty without bounds)."""
    if low is not None and high is not None:
        return f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    if low is not None:
        return f" {'>' if low_open else '>='} {low:g}"
    if high is not None:
        return f" {'<' if high_open else '<='} {high:g}"
    return ""


def checked_number(
    value: str | float,
    option: str,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
    error: type[UserError] = ConfigError,
) -> float:
    """``value`` (a number or its text) as a float that is finite and inside the range.

    Args:
        value: The number, or its text as the user wrote it.
        option: How the user named it (``--voxel-size``, ``max_time_diff``), for the message.
        low, high: Bounds (None: unbounded on that side).
        low_open, high_open: Exclude the bound itself (``> 0`` rather than ``>= 0``).
        unit: Appended to the range in the message (``metres``, ``seconds``).
        error: The error raised (an option of an input file's reader raises ``InputError``).

    Raises:
        gcut3r.errors.ConfigError: (or ``error``) Not a number, not finite, or outside the range;
            the message names ``option`` and the range, e.g. ``--voxel-size must be a finite
            number > 0 metres, got nan``.
    """
    wanted = f"a finite number{_range_text(low, high, low_open, high_open)}{' ' + unit if unit else ''}"
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise error(f"{option} must be {wanted}, got {value!r}") from None
    inside = math.isfinite(number)
    if inside and low is not None:
        inside = number > low if low_open else number >= low
    if inside and high is not None:
        inside = number < high if high_open else number <= high
    if not inside:
        raise error(f"{option} must be {wanted}, got {value}")
    return number
