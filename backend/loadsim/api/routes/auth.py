"""Log in (OAuth2 password form), log out, who am I, change one's password, API tokens for scripts."""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Annotated

from fastapi import APIRouter, Form, Request, Response
from pydantic import BaseModel, Field

from loadsim.api.deps import SESSION_COOKIE, CurrentUser, SessionDep, SignedInUser, StateDep, client_address, token_from
from loadsim.api.schemas import RowId
from loadsim.server import accounts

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


def _token_out(row) -> ApiTokenOut:
    return ApiTokenOut(id=row.id, name=row.name, username=row.user.username, created_at=row.created_at, expires_at=row.expires_at)


@router.post("/token", response_model=TokenOut, summary="log in with a username and password")
def login(
    request: Request,
    response: Response,
    username: Annotated[str, Form(min_length=1, max_length=LOGIN_USERNAME_MAX_CHARS)],
    password: Annotated[str, Form(min_length=1, max_length=LOGIN_PASSWORD_MAX_CHARS)],
    session: SessionDep,
    state: StateDep,
):
    lifetime = timedelta(hours=state.settings.session_hours)
    token = accounts.log_in(session, state.login_throttle, username, password, lifetime, client_address(request))
    response.set_cookie(
        SESSION_COOKIE, token, httponly=True, samesite="strict", secure=state.settings.secure_cookies, max_age=int(lifetime.total_seconds())
    )
    return TokenOut(access_token=token, expires_in_s=lifetime.total_seconds())


@router.post("/logout", status_code=204, summary="end this session (API tokens stay valid: revoke them with DELETE /auth/tokens/{id})")
def logout(request: Request, response: Response, session: SessionDep, _user: SignedInUser):
    accounts.log_out(session, token_from(request))
    response.delete_cookie(SESSION_COOKIE)


@router.get("/me", response_model=UserOut)
def me(user: SignedInUser):
    return UserOut(id=user.id, username=user.username, role=user.role, must_change_password=user.must_change_password)


@router.post("/password", status_code=204, summary="change one's own password (ends one's other sessions)")
def change_password(body: PasswordIn, request: Request, session: SessionDep, state: StateDep, user: SignedInUser):
    accounts.change_password(
        session, state.login_throttle, user, body.current_password, body.new_password, token_from(request), client_address(request)
    )


@router.post("/api-tokens", response_model=ApiTokenCreated, status_code=201, summary="a bearer token for automation (shown once)")
def create_api_token(body: ApiTokenIn, request: Request, session: SessionDep, user: CurrentUser):
    """The token acts as its user, with the user's role at the time of each request: a viewer's token only reads."""
    row, token = accounts.create_api_token(session, user, body.name, body.expires_in_days, client_address(request))
    expires_in_s = timedelta(days=body.expires_in_days).total_seconds()
    return ApiTokenCreated(access_token=token, expires_in_s=expires_in_s, **_token_out(row).model_dump())


@router.get("/tokens", response_model=list[ApiTokenOut], summary="API tokens not revoked nor expired: one's own; an admin's: everyone's")
def list_api_tokens(session: SessionDep, user: CurrentUser):
    return [_token_out(row) for row in accounts.live_api_tokens(session, user)]


@router.delete("/tokens/{token_id}", status_code=204, summary="revoke an API token (one's own; an admin: anyone's)")
def revoke_api_token(token_id: RowId, request: Request, session: SessionDep, user: CurrentUser):
    accounts.revoke_api_token(session, user, token_id, client_address(request))
