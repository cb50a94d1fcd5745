"""Users and roles (admin)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, status
from pydantic import BaseModel, Field
from sqlalchemy import select

from loadsim.api.deps import Admin, SessionDep, audit
from loadsim.api.security import hash_password
from loadsim.storage.models import User

router = APIRouter(prefix="/users", tags=["users"])


class UserIn(BaseModel):
    username: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")
    password: str = Field(min_length=8, max_length=200)
    role: str = Field(pattern="^(viewer|operator|admin)$")


@router.get("")
def list_users(session: SessionDep, _admin: Admin):
    return [
        {"id": u.id, "username": u.username, "role": u.role, "disabled": u.disabled}
        for u in session.scalars(select(User).order_by(User.id))
    ]


@router.post("", status_code=201)
def create_user(body: UserIn, request: Request, session: SessionDep, admin: Admin):
    if session.scalar(select(User).where(User.username == body.username)):
        raise HTTPException(status.HTTP_409_CONFLICT, f"user {body.username} exists")
    user = User(username=body.username, password_hash=hash_password(body.password), role=body.role)
    session.add(user)
    audit(session, request, admin, "user_created", body.username, role=body.role)
    session.commit()
    return {"id": user.id, "username": user.username, "role": user.role}
