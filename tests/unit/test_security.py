"""Passwords and usernames: the policy the API and the CLI share, the shipped common passwords,
the dummy verification for unknown users, and the first admin made to change a generated password."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from loadsim.server.bootstrap import ensure_admin
from loadsim.server.security import (
    _common_passwords,
    fold_username,
    hash_password,
    new_password,
    password_problem,
    username_problem,
    verify_password,
)
from loadsim.storage.db import make_engine, session_factory, upgrade_to_head
from loadsim.storage.models import User


@pytest.mark.parametrize(
    ("password", "username", "problem"),
    [
        ("eleven char", "ann", "at least 12 characters"),
        ("x" * 201, "ann", "at most 200 characters"),
        ("PASSWORD1234", "ann", "one of the most common passwords; choose another"),
        ("1q2w3e4r5t6y", "ann", "one of the most common passwords; choose another"),
        ("i-am-Ann.Smith-really", "ann.smith", "must not contain the username"),
        ("robertrobert", "Robert", "must not contain the username"),
        ("bob is my uncle", "bob", None),  # a short name is only refused as the whole password
        ("correct horse battery", "ann", None),
        ("x" * 200, "ann", None),
    ],
)
def test_the_password_policy(password, username, problem):
    assert password_problem(password, username) == problem


def test_the_shipped_list_holds_a_few_hundred_common_passwords():
    common = _common_passwords()
    assert 300 <= len(common) <= 1000
    assert {"123456", "password", "qwerty", "iloveyou", "qwertyuiopasdfgh", "password1234"} <= common
    assert all(word == word.casefold() and word.strip() == word for word in common)


def test_generated_passwords_pass_the_policy():
    assert all(password_problem(new_password(), "admin") is None for _ in range(50))


@pytest.mark.parametrize(
    ("username", "problem"),
    [
        ("ann.smith@lab-1", None),
        ("", "1 to 64 characters"),
        ("a" * 65, "1 to 64 characters"),
        ("ann smith", "only letters, digits and _ . @ -"),
        ("änn", "only letters, digits and _ . @ -"),
    ],
)
def test_usernames(username, problem):
    assert username_problem(username) == problem


def test_usernames_fold_to_one_case():
    assert fold_username("Ann.SMITH") == fold_username("ann.smith") == "ann.smith"


def test_an_unknown_user_is_never_verified():
    assert verify_password(None, "") is False and verify_password(None, "anything") is False
    stored = hash_password("correct horse battery")
    assert verify_password(stored, "correct horse battery") and not verify_password(stored, "wrong")
    assert not verify_password("not a hash", "correct horse battery")


def test_the_first_admin_must_change_the_generated_password(tmp_path):
    url = f"sqlite:///{tmp_path / 'loadsim.db'}"
    upgrade_to_head(url)
    engine = make_engine(url)
    try:
        with session_factory(engine)() as session:
            password = ensure_admin(session)
            session.commit()
            admin = session.scalars(select(User)).one()
            assert (admin.username, admin.role, admin.must_change_password) == ("admin", "admin", True)
            assert verify_password(admin.password_hash, password)
            assert ensure_admin(session) is None  # users exist: nothing made, nothing printed
    finally:
        engine.dispose()
