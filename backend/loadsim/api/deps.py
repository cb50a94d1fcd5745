"""Request dependencies: database session, the authenticated user, roles, the app's state."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from sqlalchemy import select
from sqlalchemy.orm import Session
from starlette.requests import HTTPConnection

from loadsim.api.security import token_digest
from loadsim.storage.models import ROLES, ApiToken, AuditEntry, User

__all__ = [
    "SessionDep",
    "CurrentUser",
    "Operator",
    "Admin",
    "StateDep",
    "audit",
    "SESSION_COOKIE",
    "client_address",
    "bearer_token",
    "token_from",
    "authenticate",
    "get_user",
]

SESSION_COOKIE = "loadsim_session"


def get_state(request: Request):
    return request.app.state.loadsim


StateDep = Annotated[object, Depends(get_state)]


def get_session(request: Request):
    with request.app.state.loadsim.sessions() as session:
        yield session


SessionDep = Annotated[Session, Depends(get_session)]


def bearer_token(connection: HTTPConnection) -> str | None:
    """The token of an ``Authorization: Bearer`` header, if there is one."""
    header = connection.headers.get("authorization", "")
    return header[7:].strip() if header.lower().startswith("bearer ") else None


def token_from(connection: HTTPConnection) -> str | None:
    """The bearer token, else the session cookie's (a request or a WebSocket)."""
    return bearer_token(connection) or connection.cookies.get(SESSION_COOKIE)


def authenticate(session: Session, token: str | None) -> User | None:
    """The user a bearer or session token belongs to, if it is valid."""
    if not token:
        return None
    row = session.scalar(select(ApiToken).where(ApiToken.token_sha256 == token_digest(token)))
    if row is None or row.revoked:
        return None
    if row.expires_at is not None and row.expires_at < datetime.now(UTC):
        return None
    user = session.get(User, row.user_id)
    return None if user is None or user.disabled else user


def get_user(request: Request, session: SessionDep) -> User:
    user = authenticate(session, token_from(request))
    if user is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "not authenticated", headers={"WWW-Authenticate": "Bearer"})
    return user


CurrentUser = Annotated[User, Depends(get_user)]


def _role(minimum: str):
    rank = ROLES.index(minimum)

    def check(user: CurrentUser) -> User:
        if ROLES.index(user.role) < rank:
            raise HTTPException(status.HTTP_403_FORBIDDEN, f"needs the {minimum} role (you are {user.role})")
        return user

    return check


Operator = Annotated[User, Depends(_role("operator"))]
Admin = Annotated[User, Depends(_role("admin"))]


def client_address(request: Request) -> str:
    return request.client.host if request.client else ""


def audit(session: Session, request: Request | None, user: User | None, action: str, target: str = "", **details) -> None:
    """Record an action on the machine (committed with the caller's transaction)."""
    session.add(
        AuditEntry(
            user_id=user.id if user else None,
            username=user.username if user else "",
            action=action,
            target=target[:200],
            details=details,
            remote_addr=client_address(request) if request else "",
        )
    )
