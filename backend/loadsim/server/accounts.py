"""Accounts: users and their roles, sign-in sessions, API tokens and passwords.

Each function that changes something records it in the audit log and commits.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from loadsim.server import audit
from loadsim.server.errors import Conflict, Invalid, NotFound, Throttled, Unauthenticated
from loadsim.server.security import fold_username, hash_password, new_password, new_token, password_problem, token_digest, verify_password
from loadsim.server.throttle import LoginThrottle
from loadsim.storage.models import ApiToken, User

__all__ = [
    "change_password",
    "create_api_token",
    "create_user",
    "list_users",
    "live_api_tokens",
    "log_in",
    "log_out",
    "reset_password",
    "revoke_api_token",
    "revoke_tokens",
    "token_user",
    "update_user",
]


def token_user(session: Session, token: str | None) -> User | None:
    """The enabled user a valid (unrevoked, unexpired) bearer or session token belongs to."""
    if not token:
        return None
    query = (
        select(User, ApiToken.expires_at)
        .join(ApiToken, ApiToken.user_id == User.id)
        .where(ApiToken.token_sha256 == token_digest(token), ApiToken.revoked.is_(False), User.disabled.is_(False))
    )  # one lookup on the token's unique index
    found = session.execute(query).first()
    if found is None or (found.expires_at is not None and found.expires_at < datetime.now(UTC)):
        return None
    return found.User


def revoke_tokens(session: Session, user_id: int, kinds: tuple[str, ...] = ("session", "api"), keep: str | None = None) -> None:
    """Revoke a user's tokens of ``kinds``, except the one whose digest is ``keep`` (committed by the caller)."""
    query = update(ApiToken).where(ApiToken.user_id == user_id, ApiToken.kind.in_(kinds), ApiToken.revoked.is_(False))
    if keep is not None:
        query = query.where(ApiToken.token_sha256 != keep)
    session.execute(query.values(revoked=True))


def _new_token(session: Session, user: User, name: str, kind: str, lifetime: timedelta) -> tuple[ApiToken, str]:
    """A new token of ``user`` (added to the session) and its secret, which only its digest is stored of."""
    token = new_token()
    row = ApiToken(user_id=user.id, name=name, kind=kind, token_sha256=token_digest(token), expires_at=datetime.now(UTC) + lifetime)
    session.add(row)
    return row, token


# --- signing in ------------------------------------------------------------------------


def log_in(session: Session, throttle: LoginThrottle, username: str, password: str, lifetime: timedelta, remote_addr: str) -> str:
    """A new session token for the user the password is right for; Unauthenticated if it is not
    (or the user is disabled), Throttled after too many failures of this name from this address."""
    key = (fold_username(username), remote_addr)
    if throttle.blocked(key):
        raise Throttled("too many failed logins; wait a minute")
    user = session.scalar(select(User).where(User.username == key[0]))
    # An unknown user's password is checked against a dummy hash: the answer takes as long.
    if not verify_password(user.password_hash if user else None, password) or user.disabled:
        throttle.failed(key)
        audit.record(session, None, "login_failed", key[0], remote_addr)
        session.commit()
        raise Unauthenticated("wrong username or password")
    _, token = _new_token(session, user, "session", "session", lifetime)
    audit.record(session, user, "login", "", remote_addr)
    session.commit()
    return token


def log_out(session: Session, token: str | None) -> None:
    """End the session ``token`` is (an API token stays valid: it is revoked on its own)."""
    row = session.scalar(select(ApiToken).where(ApiToken.token_sha256 == token_digest(token or "")))
    if row is not None and row.kind == "session":
        row.revoked = True
    session.commit()


def change_password(
    session: Session, throttle: LoginThrottle, user: User, current: str, new: str, token: str | None, remote_addr: str
) -> None:
    """Change ``user``'s own password and end their other sessions (all but ``token``'s)."""
    key = (fold_username(user.username), remote_addr)
    if throttle.blocked(key):
        raise Throttled("too many wrong passwords; wait a minute")
    if not verify_password(user.password_hash, current):
        throttle.failed(key)
        audit.record(session, user, "password_change_failed", user.username, remote_addr)
        session.commit()
        raise Invalid(["body", "current_password"], "not your current password")
    problem = password_problem(new, user.username)
    if problem is None and new == current:
        problem = "must differ from the current password"
    if problem is not None:
        raise Invalid(["body", "new_password"], problem)
    user.password_hash = hash_password(new)
    user.must_change_password = False
    revoke_tokens(session, user.id, kinds=("session",), keep=token_digest(token or ""))
    audit.record(session, user, "password_changed", user.username, remote_addr)
    session.commit()


# --- API tokens ------------------------------------------------------------------------


def create_api_token(session: Session, user: User, name: str, expires_in_days: int, remote_addr: str) -> tuple[ApiToken, str]:
    """A bearer token for automation, acting as ``user``; its row and its secret (shown once)."""
    row, token = _new_token(session, user, name, "api", timedelta(days=expires_in_days))
    audit.record(session, user, "api_token_created", name, remote_addr, expires_in_days=expires_in_days)
    session.commit()
    return row, token


def _api_tokens(user: User):
    """The query of the API tokens not revoked that ``user`` may see: their own; an admin's: everyone's."""
    query = select(ApiToken).where(ApiToken.kind == "api", ApiToken.revoked.is_(False))
    return query if user.role == "admin" else query.where(ApiToken.user_id == user.id)


def live_api_tokens(session: Session, user: User) -> list[ApiToken]:
    """The API tokens neither revoked nor expired that ``user`` may see, oldest first."""
    now = datetime.now(UTC)
    rows = session.scalars(_api_tokens(user).order_by(ApiToken.id))
    return [row for row in rows if row.expires_at is None or row.expires_at > now]


def revoke_api_token(session: Session, user: User, token_id: int, remote_addr: str) -> None:
    """Revoke an API token ``user`` may see; NotFound otherwise."""
    row = session.scalar(_api_tokens(user).where(ApiToken.id == token_id))
    if row is None:
        raise NotFound(f"no API token {token_id}")
    row.revoked = True
    audit.record(session, user, "api_token_revoked", row.name, remote_addr, token_id=row.id, owner=row.user.username)
    session.commit()


# --- users (admin) ---------------------------------------------------------------------


def list_users(session: Session) -> list[User]:
    return list(session.scalars(select(User).order_by(User.id)))


def _user(session: Session, user_id: int) -> User:
    user = session.get(User, user_id)
    if user is None:
        raise NotFound(f"no user {user_id}")
    return user


def _lock_out(session: Session, lease, user: User) -> None:
    """End everything a user holds: sessions, API tokens, the bench's lease."""
    revoke_tokens(session, user.id)
    lease.release(user.id)


def create_user(session: Session, admin: User | None, username: str, password: str, role: str, remote_addr: str) -> User:
    """A new user (their name folded to lower case), created by ``admin`` (None: the command line);
    Invalid for a weak password, Conflict if the name is taken."""
    username = fold_username(username)
    problem = password_problem(password, username)
    if problem is not None:
        raise Invalid(["body", "password"], problem)
    if session.scalar(select(User).where(User.username == username)):
        raise Conflict(f"user {username} exists")
    user = User(username=username, password_hash=hash_password(password), role=role)
    session.add(user)
    audit.record(session, admin, "user_created", username, remote_addr, role=role)
    session.commit()
    return user


def update_user(session: Session, lease, admin: User, user_id: int, role: str | None, disabled: bool | None, remote_addr: str) -> User:
    """Change a user's role or disable or enable them (a disabled user loses sessions, tokens and
    the lease); Conflict for disabling oneself or leaving no enabled admin."""
    user = _user(session, user_id)
    if disabled and user.id == admin.id:
        raise Conflict("you cannot disable yourself")
    role = role or user.role
    disabled = user.disabled if disabled is None else disabled
    if user.role == "admin" and not user.disabled and (role != "admin" or disabled):
        others = session.scalar(select(func.count(User.id)).where(User.role == "admin", User.disabled.is_(False), User.id != user.id))
        if not others:
            raise Conflict(f"{user.username} is the last enabled admin")
    changes = {k: v for k, v in (("role", role), ("disabled", disabled)) if v != getattr(user, k)}
    user.role, user.disabled = role, disabled
    if changes.get("disabled"):
        _lock_out(session, lease, user)
    if changes:
        audit.record(session, admin, "user_updated", user.username, remote_addr, **changes)
    session.commit()
    return user


def reset_password(session: Session, lease, admin: User, user_id: int, remote_addr: str) -> tuple[User, str]:
    """Give another user a generated password they must change, ending all they hold; the user and the password (shown once)."""
    user = _user(session, user_id)
    if user.id == admin.id:
        raise Conflict("change your own password with POST /auth/password")
    password = new_password()
    user.password_hash = hash_password(password)
    user.must_change_password = True
    _lock_out(session, lease, user)
    audit.record(session, admin, "password_reset", user.username, remote_addr)
    session.commit()
    return user, password
