"""Log in (OAuth2 password form), log out, who am I, change one's password, API tokens for scripts."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Annotated

from fastapi import APIRouter, Form, HTTPException, Request, Response, status
from pydantic import BaseModel, Field
from sqlalchemy import select

from loadsim.api.deps import (
    SESSION_COOKIE,
    CurrentUser,
    SessionDep,
    SignedInUser,
    StateDep,
    audit,
    client_address,
    revoke_tokens,
    token_from,
)
from loadsim.api.schemas import RowId, unprocessable
from loadsim.server.security import fold_username, hash_password, new_token, password_problem, token_digest, verify_password
from loadsim.storage.models import ApiToken, User

router = APIRouter(prefix="/auth", tags=["auth"])

#: Longer names are no username (they are 64 at most) and are not kept by the throttle.
LOGIN_USERNAME_MAX_CHARS = 100
#: Passwords are 200 characters at most; a longer one is a form error, not an argon2 run.
LOGIN_PASSWORD_MAX_CHARS = 1000
API_TOKEN_DEFAULT_DAYS = 90
API_TOKEN_MAX_DAYS = 365


class TokenOut(BaseModel):
    access_token: str
    token_type: str = "bearer"
    expires_in_s: float = Field(description="seconds until the token expires")


class UserOut(BaseModel):
    id: int
    username: str
    role: str
    must_change_password: bool = Field(description="until the password is changed (POST /auth/password), nothing else is allowed")


class PasswordIn(BaseModel):
    current_password: str = Field(min_length=1, max_length=LOGIN_PASSWORD_MAX_CHARS)
    new_password: str = Field(min_length=1, max_length=LOGIN_PASSWORD_MAX_CHARS, description="at least 12 characters, not a common one")


class ApiTokenIn(BaseModel):
    name: str = Field(min_length=1, max_length=100, description="what the token is for, e.g. 'nightly plan'")
    expires_in_days: int = Field(API_TOKEN_DEFAULT_DAYS, ge=1, le=API_TOKEN_MAX_DAYS, description="lifetime in days")


class ApiTokenOut(BaseModel):
    id: int
    name: str
    username: str
    created_at: datetime
    expires_at: datetime = Field(description="when it stops working")


class ApiTokenCreated(ApiTokenOut, TokenOut):
    """A new API token: the only time its secret is shown."""


def _token_out(row: ApiToken) -> ApiTokenOut:
    return ApiTokenOut(id=row.id, name=row.name, username=row.user.username, created_at=row.created_at, expires_at=row.expires_at)


def _throttle_key(request: Request, username: str) -> tuple[str, str]:
    return fold_username(username), client_address(request)


@router.post("/token", response_model=TokenOut, summary="log in with a username and password")
def login(
    request: Request,
    response: Response,
    username: Annotated[str, Form(min_length=1, max_length=LOGIN_USERNAME_MAX_CHARS)],
    password: Annotated[str, Form(min_length=1, max_length=LOGIN_PASSWORD_MAX_CHARS)],
    session: SessionDep,
    state: StateDep,
):
    key = _throttle_key(request, username)
    if state.login_throttle.blocked(key):
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, "too many failed logins; wait a minute")
    user = session.scalar(select(User).where(User.username == key[0]))
    # An unknown user's password is checked against a dummy hash: the answer takes as long.
    if not verify_password(user.password_hash if user else None, password) or user.disabled:
        state.login_throttle.failed(key)
        audit(session, request, None, "login_failed", key[0])
        session.commit()
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong username or password", headers={"WWW-Authenticate": "Bearer"})
    token = new_token()
    lifetime = timedelta(hours=state.settings.session_hours)
    session.add(
        ApiToken(user_id=user.id, name="session", kind="session", token_sha256=token_digest(token), expires_at=datetime.now(UTC) + lifetime)
    )
    audit(session, request, user, "login")
    session.commit()
    response.set_cookie(
        SESSION_COOKIE, token, httponly=True, samesite="strict", secure=state.settings.secure_cookies, max_age=int(lifetime.total_seconds())
    )
    return TokenOut(access_token=token, expires_in_s=lifetime.total_seconds())


@router.post("/logout", status_code=204, summary="end this session (API tokens stay valid: revoke them with DELETE /auth/tokens/{id})")
def logout(request: Request, response: Response, session: SessionDep, _user: SignedInUser):
    row = session.scalar(select(ApiToken).where(ApiToken.token_sha256 == token_digest(token_from(request) or "")))
    if row is not None and row.kind == "session":
        row.revoked = True
    session.commit()
    response.delete_cookie(SESSION_COOKIE)


@router.get("/me", response_model=UserOut)
def me(user: SignedInUser):
    return UserOut(id=user.id, username=user.username, role=user.role, must_change_password=user.must_change_password)


@router.post("/password", status_code=204, summary="change one's own password (ends one's other sessions)")
def change_password(body: PasswordIn, request: Request, session: SessionDep, state: StateDep, user: SignedInUser):
    key = _throttle_key(request, user.username)
    if state.login_throttle.blocked(key):
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, "too many wrong passwords; wait a minute")
    if not verify_password(user.password_hash, body.current_password):
        state.login_throttle.failed(key)
        audit(session, request, user, "password_change_failed", user.username)
        session.commit()
        raise unprocessable(["body", "current_password"], "not your current password")
    problem = password_problem(body.new_password, user.username)
    if problem is None and body.new_password == body.current_password:
        problem = "must differ from the current password"
    if problem is not None:
        raise unprocessable(["body", "new_password"], problem)
    user.password_hash = hash_password(body.new_password)
    user.must_change_password = False
    revoke_tokens(session, user.id, kinds=("session",), keep=token_digest(token_from(request) or ""))
    audit(session, request, user, "password_changed", user.username)
    session.commit()


@router.post("/api-tokens", response_model=ApiTokenCreated, status_code=201, summary="a bearer token for automation (shown once)")
def create_api_token(body: ApiTokenIn, request: Request, session: SessionDep, user: CurrentUser):
    """The token acts as its user, with the user's role at the time of each request: a viewer's token only reads."""
    token = new_token()
    lifetime = timedelta(days=body.expires_in_days)
    row = ApiToken(user_id=user.id, name=body.name, kind="api", token_sha256=token_digest(token), expires_at=datetime.now(UTC) + lifetime)
    session.add(row)
    audit(session, request, user, "api_token_created", body.name, expires_in_days=body.expires_in_days)
    session.commit()
    return ApiTokenCreated(access_token=token, expires_in_s=lifetime.total_seconds(), **_token_out(row).model_dump())


def _live_api_tokens(user: User):
    query = select(ApiToken).where(ApiToken.kind == "api", ApiToken.revoked.is_(False))
    return query if user.role == "admin" else query.where(ApiToken.user_id == user.id)


@router.get("/tokens", response_model=list[ApiTokenOut], summary="API tokens not revoked nor expired: one's own; an admin's: everyone's")
def list_api_tokens(session: SessionDep, user: CurrentUser):
    now = datetime.now(UTC)
    rows = session.scalars(_live_api_tokens(user).order_by(ApiToken.id))
    return [_token_out(row) for row in rows if row.expires_at is None or row.expires_at > now]


@router.delete("/tokens/{token_id}", status_code=204, summary="revoke an API token (one's own; an admin: anyone's)")
def revoke_api_token(token_id: RowId, request: Request, session: SessionDep, user: CurrentUser):
    row = session.scalar(_live_api_tokens(user).where(ApiToken.id == token_id))
    if row is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no API token {token_id}")
    row.revoked = True
    audit(session, request, user, "api_token_revoked", row.name, token_id=row.id, owner=row.user.username)
    session.commit()
