"""Exclusive control of the bench: one operator holds the lease; it expires unless renewed,
but never while the bench is in use under it (a run in progress holds its bench)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Lease", "LeaseHolder"]


@dataclass(frozen=True)
class LeaseHolder:
    user_id: int
    username: str
    expires_monotonic: float
    purpose: str = "operator"


class Lease:
    """Who controls the bench. Only the holder may arm, start, or change the controller.

    ``in_use()`` names what the bench is doing under the lease (``"run 3f2a..."``) or is None:
    while it names something, the lease does not expire. ``on_end(holder)`` is called, outside
    the lock, once a holder's lease has ended by release or expiry (the server disarms then).
    """

    def __init__(
        self, duration_s: float, in_use: Callable[[], str | None] = lambda: None, on_end: Callable[[LeaseHolder], None] = lambda _h: None
    ):
        self.duration_s = duration_s
        self.in_use = in_use
        self._on_end = on_end
        self._holder: LeaseHolder | None = None
        self._lock = threading.Lock()

    def _current(self) -> tuple[LeaseHolder | None, LeaseHolder | None]:
        """(the holder, a holder that has just expired); call with the lock held."""
        lapsed = self._holder
        if lapsed is not None and lapsed.expires_monotonic < time.monotonic() and self.in_use() is None:
            self._holder = None
            return None, lapsed
        return self._holder, None

    def _ended(self, holder: LeaseHolder | None) -> None:
        if holder is not None:
            self._on_end(holder)

    def holder(self) -> LeaseHolder | None:
        with self._lock:
            current, lapsed = self._current()
        self._ended(lapsed)
        return current

    def take(self, user_id: int, username: str, purpose: str = "operator", duration_s: float | None = None) -> LeaseHolder | None:
        """Take or renew; returns None when someone else holds it."""
        with self._lock:
            current, lapsed = self._current()
            if current is None or current.user_id == user_id:
                self._holder = current = LeaseHolder(user_id, username, time.monotonic() + (duration_s or self.duration_s), purpose)
            else:
                current = None
        self._ended(lapsed)
        return current

    def release(self, user_id: int) -> bool:
        with self._lock:
            current, lapsed = self._current()
            released = current is not None and current.user_id == user_id
            if released:
                self._holder = None
        self._ended(lapsed or (current if released else None))
        return released

    def held_by(self, user_id: int) -> bool:
        current = self.holder()
        return current is not None and current.user_id == user_id

    def describe(self) -> dict | None:
        """The holder as the API shows it. A read only (the event loop calls it): a lease seen
        lapsed shows as none, and is ended, with its disarm, by the watch thread or the next change."""
        current = self._holder
        if current is None or (current.expires_monotonic < time.monotonic() and self.in_use() is None):
            return None
        return {
            "username": current.username,
            "purpose": current.purpose,
            "expires_in_s": round(max(current.expires_monotonic - time.monotonic(), 0.0), 1),
        }

    def watch(self, stop: threading.Event, period_s: float = 0.5) -> threading.Thread:
        """A thread noticing expiry (so ``on_end`` runs with nobody asking) until ``stop`` is set."""

        def loop() -> None:
            while not stop.wait(period_s):
                self.holder()

        thread = threading.Thread(target=loop, name="lease-watch", daemon=True)
        thread.start()
        return thread
