"""How much of the thread that takes thrust the inline rebuilds may use.

A payload stream faster than its rebuilds must not starve thrust, so inline rebuilds get at
most a ``share`` of the thread's time. The share is a budget over time, not a rest after each
rebuild: a rest as long as the rebuild before it delayed every payload message that arrived a
little early (arrivals jitter by milliseconds), although the stream as a whole needed far less
than half the thread. The budget refills at ``share`` seconds per second up to ``burst`` (it
refills during a rebuild too, below), and a rebuild starts only while the budget holds what the
last one cost it, ``(1 - share)`` of its time (at most the whole burst): so after a quiet
spell a few short rebuilds run back to back, never two long ones (two just under the 10 ms
inline budget would have held thrust for 16 ms), and a flood settles at the share.

A rebuild costs the budget its processor time, and refills it by the share of that time only
(between rebuilds, by the share of the elapsed time): a rebuild that other processes
preempted used the thread no more than one that ran at once, so it holds the next one back no
longer; and time it spent preempted does not fill the budget either, so rebuilds stretched by
a busy machine still rest between them (with the node's share of one half, a flood of
rebuilds stretched s times settles at s / (s + 1) of the wall time: half for s = 1).
"""

from __future__ import annotations

import math


class RebuildPacer:
    """A budget of rebuild time: ``share`` of the elapsed time, at most ``burst`` saved up."""

    def __init__(self, share: float = 0.5, burst: float = 0.004) -> None:
        if not 0.0 < share <= 1.0:
            raise ValueError(f'share must be in (0, 1], got {share!r}')
        if not burst >= 0.0:
            raise ValueError(f'burst must be >= 0, got {burst!r}')
        self.share = share
        self.burst = burst
        self._credit = burst
        self._at: float | None = None  # steady time of ``_credit``
        self._last = 0.0  # s, the last rebuild's time

    def _credit_at(self, now: float) -> float:
        if self._at is None:
            return self._credit
        return min(self.burst, self._credit + self.share * max(0.0, now - self._at))

    def wait(self, now: float) -> float:
        """Seconds until a rebuild may start (0 when it may start now)."""
        need = min(self.burst, (1.0 - self.share) * self._last)
        credit = self._credit_at(now)
        return 0.0 if credit >= need else (need - credit) / self.share

    def spent(self, start: float, end: float, cost: float | None = None) -> None:
        """A rebuild ran from ``start`` to ``end`` (steady seconds) and cost ``cost``
        seconds of the thread's processor time (by default, or when not a number, the whole
        interval)."""
        elapsed = max(0.0, end - start)
        measured = cost is not None and math.isfinite(cost)
        took = self._last = min(elapsed, max(0.0, cost)) if measured else elapsed
        # The budget refills during the rebuild too, so that a flood settles at the share.
        self._credit = min(self.burst, self._credit_at(start) - (1.0 - self.share) * took)
        self._at = end
