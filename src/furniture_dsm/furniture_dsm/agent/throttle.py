"""At most one warning per kind of bad input per period: :class:`WarningThrottle`.

Used by the agent node, the ward relay and the simulator node alike.
"""

from __future__ import annotations

from typing import Optional

__all__ = ["WarningThrottle"]


class WarningThrottle:
    """At most one warning per key (e.g. topic and field) per ``period_s``; counts the rest.

    ``throttle(key, now_s)`` returns None when the warning is to be held back, else the number
    of warnings of that key held back since the last one (0 the first time).
    """

    def __init__(self, period_s: float = 5.0):
        self.period_s = float(period_s)
        self._last: dict = {}
        self._held: dict = {}

    def would_say(self, key, now_s: float) -> bool:
        """A warning of ``key`` now would be said (not held back); nothing is counted."""
        last = self._last.get(key)
        return last is None or now_s - last >= self.period_s

    def __call__(self, key, now_s: float) -> Optional[int]:
        last = self._last.get(key)
        if last is not None and now_s - last < self.period_s:
            self._held[key] = self._held.get(key, 0) + 1
            return None
        self._last[key] = now_s
        return self._held.pop(key, 0)
