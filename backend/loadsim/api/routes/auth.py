"""Log in (OAuth2 password form), who am I, API tokens for scripts."""

from __future__ import annotations

import time
from datetime import UTC, datetime, timedelta
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request, Response, status
from fastapi.security import OAuth2PasswordRequestForm
from pydantic import BaseModel, Field
from sqlalchemy import select

from loadsim.api.deps import SESSION_COOKIE, CurrentUser, SessionDep, StateDep, audit, client_address
from loadsim.api.security import new_token, token_digest, verify_password
from loadsim.storage.models import ApiToken, User

router = APIRouter(prefix="/auth", tags=["auth"])


class TokenOut(BaseModel):
    access_token: str
    token_type: str = "bearer"
    expires_in_s: float | None = Field(None, description="seconds until the token expires; none for API tokens")


class UserOut(BaseModel):
    id: int
    username: str
    role: str


class ApiTokenIn(BaseModel):
    name: str = Field(min_length=1, max_length=100, description="what the token is for, e.g. 'nightly plan'")


def _throttled(state, key: tuple[str, str]) -> bool:
    now = time.monotonic()
    window = state.settings.login_window_s
    recent = [t for t in state.login_failures.get(key, []) if now - t < window]
    state.login_failures[key] = recent
    return len(recent) >= state.settings.login_failures


@router.post("/token", response_model=TokenOut, summary="log in with a username and password")
def login(
    request: Request, response: Response, form: Annotated[OAuth2PasswordRequestForm, Depends()], session: SessionDep, state: StateDep
):
    key = (form.username, client_address(request))
    if _throttled(state, key):
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, "too many failed logins; wait a minute")
    user = session.scalar(select(User).where(User.username == form.username))
    if user is None or user.disabled or not verify_password(user.password_hash, form.password):
        state.login_failures.setdefault(key, []).append(time.monotonic())
        audit(session, request, None, "login_failed", form.username)
        session.commit()
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong username or password", headers={"WWW-Authenticate": "Bearer"})
    token = new_token()
    lifetime = timedelta(hours=state.settings.session_hours)
    session.add(
        ApiToken(
            user_id=user.id,
            name="session",
            kind="session",
            token_sha256=token_digest(token),
            expires_at=datetime.now(UTC) + lifetime,
        )
    )
    audit(session, request, user, "login")
    session.commit()
    response.set_cookie(
        SESSION_COOKIE, token, httponly=True, samesite="strict", secure=state.settings.secure_cookies, max_age=int(lifetime.total_seconds())
    )
    return TokenOut(access_token=token, expires_in_s=lifetime.total_seconds())


@router.post("/logout", status_code=204, summary="end this session")
def logout(request: Request, response: Response, session: SessionDep, user: CurrentUser):
    token = request.cookies.get(SESSION_COOKIE) or request.headers.get("authorization", "")[7:]
    row = session.scalar(select(ApiToken).where(ApiToken.token_sha256 == token_digest(token)))
    if row is not None and row.kind == "session":
        row.revoked = True
    session.commit()
    response.delete_cookie(SESSION_COOKIE)


@router.get("/me", response_model=UserOut)
def me(user: CurrentUser):
    return UserOut(id=user.id, username=user.username, role=user.role)


@router.post("/api-tokens", response_model=TokenOut, status_code=201, summary="a bearer token for automation (shown once)")
def create_api_token(body: ApiTokenIn, request: Request, session: SessionDep, user: CurrentUser):
    token = new_token()
    session.add(ApiToken(user_id=user.id, name=body.name, kind="api", token_sha256=token_digest(token)))
    audit(session, request, user, "api_token_created", body.name)
    session.commit()
    return TokenOut(access_token=token)
