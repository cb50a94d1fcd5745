"""Lifecycles as transition tables: every allowed change of state is a row, any other is refused.

The bench's state machine (:mod:`loadsim.runtime.states`) is the model; runs, plan executions,
their steps and background jobs follow the same rule, so a refused transition is named the
same way everywhere.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["Lifecycle", "TransitionError"]


class TransitionError(ValueError):
    """An event the thing cannot take in its present state."""


@dataclass(frozen=True)
class Lifecycle:
    """A named transition table: ``(state, event) -> next state``."""

    name: str
    table: Mapping[tuple[str, str], str]

    def next(self, state: str, event: str) -> str:
        """The state after ``event``, or TransitionError saying why not and what is allowed."""
        try:
            return self.table[(state, event)]
        except KeyError:
            allowed = sorted(e for (s, e) in self.table if s == state)
            raise TransitionError(
                f"{self.name}: cannot {event} while {state}" + (f" (allowed: {', '.join(allowed)})" if allowed else "")
            ) from None

    @property
    def states(self) -> frozenset[str]:
        return frozenset(s for s, _ in self.table) | frozenset(self.table.values())

    @property
    def live(self) -> frozenset[str]:
        """The states some event leaves (the others are final)."""
        return frozenset(s for s, _ in self.table)

    def final(self, state: str) -> bool:
        """Whether no event leaves ``state``."""
        return state not in self.live
