"""Exclusive control of the bench: one operator holds the lease; it expires unless renewed."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

__all__ = ["Lease", "LeaseHolder"]


@dataclass(frozen=True)
class LeaseHolder:
    user_id: int
    username: str
    expires_monotonic: float
    purpose: str = "operator"


class Lease:
    """Who controls the bench. Only the holder may arm, start, or change the controller."""

    def __init__(self, duration_s: float):
        self.duration_s = duration_s
        self._holder: LeaseHolder | None = None
        self._lock = threading.Lock()

    def _current(self) -> LeaseHolder | None:
        """The holder, expiring it if due; call with the lock held."""
        if self._holder is not None and self._holder.expires_monotonic < time.monotonic():
            self._holder = None
        return self._holder

    def holder(self) -> LeaseHolder | None:
        with self._lock:
            return self._current()

    def take(self, user_id: int, username: str, purpose: str = "operator", duration_s: float | None = None) -> LeaseHolder | None:
        """Take or renew; returns None when someone else holds it."""
        with self._lock:
            current = self._current()
            if current is not None and current.user_id != user_id:
                return None
            self._holder = LeaseHolder(user_id, username, time.monotonic() + (duration_s or self.duration_s), purpose)
            return self._holder

    def release(self, user_id: int) -> bool:
        with self._lock:
            current = self._current()
            if current is None or current.user_id != user_id:
                return False
            self._holder = None
            return True

    def held_by(self, user_id: int) -> bool:
        current = self.holder()
        return current is not None and current.user_id == user_id

    def describe(self) -> dict | None:
        current = self.holder()
        if current is None:
            return None
        return {
            "username": current.username,
            "purpose": current.purpose,
            "expires_in_s": round(current.expires_monotonic - time.monotonic(), 1),
        }
