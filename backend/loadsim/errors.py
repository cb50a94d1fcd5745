"""Errors that reach users as one clear line, never as a traceback."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the CLI's start stays free of pydantic until a command needs it
    from pydantic import ValidationError

__all__ = ["ConfigError", "describe_validation_error"]


class ConfigError(ValueError):
    """A bench configuration, profile or command-line value that cannot be used."""


def describe_validation_error(exc: ValidationError, prefix: str = "") -> str:
    """One line per problem, each naming the dotted key and the reason."""
    lines = []
    for err in exc.errors():
        key = ".".join(str(part) for part in err["loc"] if part not in ("function-after",))
        reason = err["msg"].removeprefix("Value error, ")
        where = f"{prefix}{key}" if key else prefix.rstrip(".") or "value"
        lines.append(f"{where}: {reason}")
    return "; ".join(lines)
