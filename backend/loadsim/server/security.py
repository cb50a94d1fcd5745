"""Passwords (argon2, a policy), usernames (case-insensitive), tokens (random, stored as SHA-256 only)."""

from __future__ import annotations

import functools
import hashlib
import re
import secrets
from importlib.resources import files

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

__all__ = [
    "USERNAME_PATTERN",
    "USERNAME_MAX_CHARS",
    "PASSWORD_MIN_CHARS",
    "PASSWORD_MAX_CHARS",
    "fold_username",
    "username_problem",
    "password_problem",
    "hash_password",
    "verify_password",
    "new_token",
    "token_digest",
    "new_password",
]

USERNAME_PATTERN = r"^[A-Za-z0-9_.@-]+$"
USERNAME_MAX_CHARS = 64
PASSWORD_MIN_CHARS = 12
PASSWORD_MAX_CHARS = 200

_hasher = PasswordHasher()
#: Verified instead when the username is unknown, so that a login takes as long either way.
_DUMMY_HASH = _hasher.hash(secrets.token_urlsafe(16))


def fold_username(username: str) -> str:
    """The stored and compared form of a username: "Admin" and "admin" are one user."""
    return username.casefold()


def username_problem(username: str) -> str | None:
    """Why ``username`` cannot name a user, or None."""
    if not 1 <= len(username) <= USERNAME_MAX_CHARS:
        return f"1 to {USERNAME_MAX_CHARS} characters"
    if not re.fullmatch(USERNAME_PATTERN, username):
        return "only letters, digits and _ . @ -"
    return None


@functools.cache
def _common_passwords() -> frozenset[str]:
    text = files("loadsim.server").joinpath("common_passwords.txt").read_text(encoding="utf-8")
    return frozenset(line.strip().casefold() for line in text.splitlines() if line.strip() and not line.startswith("#"))


def password_problem(password: str, username: str) -> str | None:
    """Why ``password`` is not good enough for ``username``, or None (the API and the CLI both ask this)."""
    if len(password) < PASSWORD_MIN_CHARS:
        return f"at least {PASSWORD_MIN_CHARS} characters"
    if len(password) > PASSWORD_MAX_CHARS:
        return f"at most {PASSWORD_MAX_CHARS} characters"
    folded, name = password.casefold(), fold_username(username)
    if folded in _common_passwords():
        return "one of the most common passwords; choose another"
    if name and (folded == name or (len(name) >= 4 and name in folded)):
        return "must not contain the username"
    return None


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(password_hash: str | None, password: str) -> bool:
    """Whether ``password`` matches; with no hash (an unknown user) a dummy is verified, so both take as long."""
    try:
        return _hasher.verify(password_hash or _DUMMY_HASH, password) and password_hash is not None
    except (VerificationError, InvalidHashError):
        return False


def new_token() -> str:
    """A bearer token: 32 random bytes, URL-safe."""
    return "lsim_" + secrets.token_urlsafe(32)


def token_digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def new_password() -> str:
    """A generated password (the first admin's, a reset's), shown once: 16 URL-safe characters."""
    return secrets.token_urlsafe(12)
