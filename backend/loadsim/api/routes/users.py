"""Users and roles (admin): create, list, change a role, disable and enable, reset a password."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from fastapi import APIRouter, HTTPException, Request, status
from pydantic import BaseModel, Field, model_validator
from sqlalchemy import func, select

from loadsim.api.deps import Admin, SessionDep, StateDep, audit, revoke_tokens
from loadsim.api.schemas import RowId, unprocessable
from loadsim.server.security import (
    PASSWORD_MAX_CHARS,
    USERNAME_MAX_CHARS,
    USERNAME_PATTERN,
    fold_username,
    hash_password,
    new_password,
    password_problem,
)
from loadsim.storage.models import User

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


def _out(user: User) -> UserOut:
    return UserOut(
        id=user.id,
        username=user.username,
        role=user.role,
        disabled=user.disabled,
        must_change_password=user.must_change_password,
        created_at=user.created_at,
    )


def _target(session, user_id: int) -> User:
    user = session.get(User, user_id)
    if user is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no user {user_id}")
    return user


def _lock_out(session, state, user: User) -> None:
    """End everything a user holds: sessions, API tokens, the bench's lease."""
    revoke_tokens(session, user.id)
    state.lease.release(user.id)


@router.get("", response_model=list[UserOut])
def list_users(session: SessionDep, _admin: Admin):
    return [_out(u) for u in session.scalars(select(User).order_by(User.id))]


@router.post("", response_model=UserOut, status_code=201)
def create_user(body: UserIn, request: Request, session: SessionDep, admin: Admin):
    username = fold_username(body.username)
    problem = password_problem(body.password, username)
    if problem is not None:
        raise unprocessable(["body", "password"], problem)
    if session.scalar(select(User).where(User.username == username)):
        raise HTTPException(status.HTTP_409_CONFLICT, f"user {username} exists")
    user = User(username=username, password_hash=hash_password(body.password), role=body.role)
    session.add(user)
    audit(session, request, admin, "user_created", username, role=body.role)
    session.commit()
    return _out(user)


@router.patch("/{user_id}", response_model=UserOut, summary="change a user's role, disable or enable them")
def update_user(user_id: RowId, body: UserPatch, request: Request, session: SessionDep, state: StateDep, admin: Admin):
    user = _target(session, user_id)
    if body.disabled and user.id == admin.id:
        raise HTTPException(status.HTTP_409_CONFLICT, "you cannot disable yourself")
    role = body.role or user.role
    disabled = user.disabled if body.disabled is None else body.disabled
    if user.role == "admin" and not user.disabled and (role != "admin" or disabled):
        others = session.scalar(select(func.count(User.id)).where(User.role == "admin", User.disabled.is_(False), User.id != user.id))
        if not others:
            raise HTTPException(status.HTTP_409_CONFLICT, f"{user.username} is the last enabled admin")
    changes = {k: v for k, v in (("role", role), ("disabled", disabled)) if v != getattr(user, k)}
    user.role, user.disabled = role, disabled
    if changes.get("disabled"):
        _lock_out(session, state, user)
    if changes:
        audit(session, request, admin, "user_updated", user.username, **changes)
    session.commit()
    return _out(user)


@router.post("/{user_id}/password-reset", response_model=PasswordReset, summary="a new generated password; the user must change it")
def reset_password(user_id: RowId, request: Request, session: SessionDep, state: StateDep, admin: Admin):
    user = _target(session, user_id)
    if user.id == admin.id:
        raise HTTPException(status.HTTP_409_CONFLICT, "change your own password with POST /auth/password")
    password = new_password()
    user.password_hash = hash_password(password)
    user.must_change_password = True
    _lock_out(session, state, user)
    audit(session, request, admin, "password_reset", user.username)
    session.commit()
    return PasswordReset(username=user.username, password=password)
