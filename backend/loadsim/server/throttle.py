"""The failed-login throttle: a bounded table of recent failures per (username, address)."""

from __future__ import annotations

import threading
import time
from collections import OrderedDict, deque

__all__ = ["LoginThrottle"]


class LoginThrottle:
    """At most ``max_failures`` failed logins per key within ``window_s``; then refused until they age out.

    The table holds at most ``max_keys`` keys, least recently failed dropped first, and
    forgets a key once its last failure is older than the window, so neither a flood of
    made-up usernames nor time makes it grow without bound.
    """

    def __init__(self, max_failures: int, window_s: float, max_keys: int = 10_000):
        self.max_failures = max_failures
        self.window_s = window_s
        self.max_keys = max_keys
        self._failures: OrderedDict[tuple[str, str], deque[float]] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._failures)

    def _expire(self, now: float) -> None:
        """Drop keys whose last failure left the window (oldest first); call with the lock held."""
        while self._failures:
            key, times = next(iter(self._failures.items()))
            if now - times[-1] < self.window_s:
                break
            del self._failures[key]

    def blocked(self, key: tuple[str, str]) -> bool:
        now = time.monotonic()
        with self._lock:
            self._expire(now)
            times = self._failures.get(key)
            return times is not None and sum(now - t < self.window_s for t in times) >= self.max_failures

    def failed(self, key: tuple[str, str]) -> None:
        now = time.monotonic()
        with self._lock:
            self._expire(now)
            times = self._failures.pop(key, None) or deque(maxlen=self.max_failures)
            times.append(now)
            self._failures[key] = times  # now the most recent
            while len(self._failures) > self.max_keys:
                self._failures.popitem(last=False)
