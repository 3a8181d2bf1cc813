"""Physical quantities as people read them: 1.37 kN, 200 kN/m."""

from __future__ import annotations

_PREFIXES = ((1e6, 'M'), (1e3, 'k'))

# The largest thrust magnitude taken, N (tools and node alike): a margin 1 - P / P_cr stays a
# finite number, and no hull comes near it.
MAX_THRUST_N = 1e15


def with_prefix(value: float, unit: str, digits: int = 3) -> str:
    """``value`` in ``unit`` with a k or M prefix and ``digits`` significant digits."""
    for scale, prefix in _PREFIXES:
        if abs(value) >= scale:
            return f'{value / scale:.{digits}g} {prefix}{unit}'
    return f'{value:.{digits}g} {unit}'


def significant(value: float | None, digits: int = 6) -> str:
    """``value`` with at most ``digits`` significant digits (exponent form when huge or tiny).

    None reads 'none'; infinities and NaN read 'inf', '-inf', 'nan'.
    """
    if value is None:
        return 'none'
    return f'{value:.{digits}g}'
