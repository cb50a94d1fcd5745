"""Users and roles (admin): create, list, change a role, disable and enable, reset a password."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field, model_validator

from loadsim.api.deps import Admin, SessionDep, StateDep, client_address
from loadsim.api.schemas import RowId
from loadsim.server import accounts
from loadsim.server.security import PASSWORD_MAX_CHARS, USERNAME_MAX_CHARS, USERNAME_PATTERN

router = APIRouter(prefix="/users", tags=["users"])

Role = Literal["viewer", "operator", "admin"]


class UserIn(BaseModel):
    username: str = Field(min_length=1, max_length=USERNAME_MAX_CHARS, pattern=USERNAME_PATTERN, description="stored in lower case")
    password: str = Field(min_length=1, max_length=PASSWORD_MAX_CHARS, description="at least 12 characters, not a common one")
    role: Role


class UserPatch(BaseModel):
    role: Role | None = None
    disabled: bool | None = Field(None, description="a disabled user's sessions and tokens are revoked")

    @model_validator(mode="after")
    def _something(self):
        if self.role is None and self.disabled is None:
            raise ValueError("give role or disabled")
        return self


class UserOut(BaseModel):
    id: int
    username: str
    role: str
    disabled: bool
    must_change_password: bool
    created_at: datetime


class PasswordReset(BaseModel):
    username: str
    password: str = Field(description="generated, shown once; the user must change it at their next login")


def _out(user) -> UserOut:
    return UserOut(
        id=user.id,
        username=user.username,
        role=user.role,
        disabled=user.disabled,
        must_change_password=user.must_change_password,
        created_at=user.created_at,
    )


@router.get("", response_model=list[UserOut])
def list_users(session: SessionDep, _admin: Admin):
    return [_out(u) for u in accounts.list_users(session)]


@router.post("", response_model=UserOut, status_code=201)
def create_user(body: UserIn, request: Request, session: SessionDep, admin: Admin):
    return _out(accounts.create_user(session, admin, body.username, body.password, body.role, client_address(request)))


@router.patch("/{user_id}", response_model=UserOut, summary="change a user's role, disable or enable them")
def update_user(user_id: RowId, body: UserPatch, request: Request, session: SessionDep, state: StateDep, admin: Admin):
    return _out(accounts.update_user(session, state.lease, admin, user_id, body.role, body.disabled, client_address(request)))


@router.post("/{user_id}/password-reset", response_model=PasswordReset, summary="a new generated password; the user must change it")
def reset_password(user_id: RowId, request: Request, session: SessionDep, state: StateDep, admin: Admin):
    user, password = accounts.reset_password(session, state.lease, admin, user_id, client_address(request))
    return PasswordReset(username=user.username, password=password)
