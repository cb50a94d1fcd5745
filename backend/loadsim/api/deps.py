"""Request dependencies: database session, the authenticated user, roles, the app's state, the client's address."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import APIKeyCookie, HTTPAuthorizationCredentials, HTTPBearer
from fastapi.security.utils import get_authorization_scheme_param
from sqlalchemy.orm import Session
from starlette.requests import HTTPConnection

from loadsim.server.accounts import token_user
from loadsim.storage.models import ROLES, User

__all__ = [
    "SessionDep",
    "SignedInUser",
    "CurrentUser",
    "Operator",
    "Admin",
    "StateDep",
    "SESSION_COOKIE",
    "client_address",
    "bearer_token",
    "token_from",
    "authenticate",
    "get_signed_in",
    "get_user",
]

SESSION_COOKIE = "loadsim_session"

#: The two ways to authenticate, as the OpenAPI schema declares them; a bearer token is read first.
_bearer = HTTPBearer(scheme_name="bearer", description="an API token (POST /api/v1/auth/token) or a session's", auto_error=False)
_session_cookie = APIKeyCookie(
    name=SESSION_COOKIE, scheme_name="session_cookie", description="the browser's session, set by signing in", auto_error=False
)


# The dependencies that do no I/O are ``async``: FastAPI runs a plain ``def`` dependency in its
# thread pool, and each hand-off to a thread and back costs a GIL switch (up to 5 ms on a busy
# loop), several per request. The session is made and closed on the loop too (no I/O until a
# query; closing returns its connection to the pool); the token's lookup stays in the pool.


async def get_state(request: Request):
    return request.app.state.loadsim


StateDep = Annotated[object, Depends(get_state)]


async def get_session(request: Request):
    with request.app.state.loadsim.sessions() as session:
        yield session


SessionDep = Annotated[Session, Depends(get_session)]


def bearer_token(connection: HTTPConnection) -> str | None:
    """The token of an ``Authorization: Bearer`` header, if there is one."""
    scheme, token = get_authorization_scheme_param(connection.headers.get("authorization"))  # as HTTPBearer reads it
    return token if scheme.lower() == "bearer" and token else None


def token_from(connection: HTTPConnection) -> str | None:
    """The bearer token, else the session cookie's (a request or a WebSocket)."""
    return bearer_token(connection) or connection.cookies.get(SESSION_COOKIE)


def authenticate(session: Session, token: str | None) -> User | None:
    """The user a bearer or session token belongs to, if it is valid and they may act
    (not while they must change a generated password)."""
    user = token_user(session, token)
    return None if user is None or user.must_change_password else user


def get_signed_in(
    session: SessionDep,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    cookie: Annotated[str | None, Depends(_session_cookie)],
) -> User:
    """The user of the bearer token, else of the session cookie; 401 without a valid one."""
    user = token_user(session, (bearer.credentials if bearer else None) or cookie)
    if user is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "not authenticated", headers={"WWW-Authenticate": "Bearer"})
    return user


#: Any signed-in user, even one who must change their password first (me, logout, password).
SignedInUser = Annotated[User, Depends(get_signed_in)]


async def get_user(user: SignedInUser) -> User:
    if user.must_change_password:
        raise HTTPException(status.HTTP_403_FORBIDDEN, "change your password first (POST /api/v1/auth/password)")
    return user


CurrentUser = Annotated[User, Depends(get_user)]


def _role(minimum: str):
    rank = ROLES.index(minimum)

    async def check(user: CurrentUser) -> User:
        if ROLES.index(user.role) < rank:
            raise HTTPException(status.HTTP_403_FORBIDDEN, f"needs the {minimum} role (you are {user.role})")
        return user

    return check


Operator = Annotated[User, Depends(_role("operator"))]
Admin = Annotated[User, Depends(_role("admin"))]


def client_address(request: Request) -> str:
    return request.client.host if request.client else ""
