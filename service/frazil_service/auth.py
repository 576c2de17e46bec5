"""Users and API tokens.

A token is 32 random bytes (URL-safe base64, prefixed `fzl_`); the database keeps only its
SHA-256 (a random 256-bit secret needs no slow hash: there is nothing to brute-force).

Modes (setting `auth`): `on`: every /v1 request needs `Authorization: Bearer <token>`
(401 without); `off`: requests without a token act as the built-in admin `local`;
`auto` (default): like `off` while no user with a token exists, like `on` from the first
`frazil-service users add`. A valid token always acts as its user; an invalid one is 401.
"""
from __future__ import annotations

import hashlib
import ipaddress
import secrets
import threading
import time
from dataclasses import dataclass
from typing import Optional

from sqlalchemy import select

from .db import Database
from .models import User

LOCAL_USER = "local"
TOKEN_PREFIX = "fzl_"


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def new_token() -> str:
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


@dataclass(frozen=True)
class Principal:
    id: int
    name: str
    is_admin: bool


class UserError(ValueError):
    pass


def add_user(db: Database, name: str, admin: bool = False) -> str:
    """Creates a user; returns the token (shown once, never stored)."""
    if not name or len(name) > 64 or not all(c.isalnum() or c in "_.-@" for c in name):
        raise UserError("a user name is 1-64 characters: letters, digits, _ . - @")
    if name == LOCAL_USER:
        raise UserError(f"'{LOCAL_USER}' is the built-in user of the open (no-auth) mode")
    token = new_token()
    with db.write() as s:
        if s.execute(select(User).where(User.name == name)).scalar_one_or_none() is not None:
            raise UserError(f"user '{name}' exists")
        s.add(User(name=name, token_hash=hash_token(token), is_admin=admin, created_at=time.time(),
                   last_served_at=0.0))
    return token


def rotate_token(db: Database, name: str) -> str:
    token = new_token()
    with db.write() as s:
        user = s.execute(select(User).where(User.name == name)).scalar_one_or_none()
        if user is None or name == LOCAL_USER:
            raise UserError(f"no user '{name}'")
        user.token_hash = hash_token(token)
    return token


def list_users(db: Database) -> list[User]:
    with db.read() as s:
        return list(s.execute(select(User).order_by(User.id)).scalars())


def ensure_local_user(db: Database) -> int:
    with db.write() as s:
        user = s.execute(select(User).where(User.name == LOCAL_USER)).scalar_one_or_none()
        if user is None:
            user = User(name=LOCAL_USER, token_hash=None, is_admin=True, created_at=time.time(), last_served_at=0.0)
            s.add(user)
            s.flush()
        return user.id


class Authenticator:
    """Token -> Principal with a short cache, so that status polling costs no user query."""

    def __init__(self, db: Database, mode: str, ttl_s: float = 2.0):
        self.db, self.mode, self.ttl = db, mode, ttl_s
        self._cache: dict[str, tuple[float, Optional[Principal]]] = {}
        self._open: tuple[float, bool] = (0.0, False)
        self._lock = threading.Lock()
        self.local: Optional[Principal] = None

    def start(self) -> None:
        uid = ensure_local_user(self.db)
        self.local = Principal(uid, LOCAL_USER, True)

    def open_mode(self) -> bool:
        if self.mode == "off":
            return True
        if self.mode == "on":
            return False
        now = time.monotonic()
        at, value = self._open
        if now - at < self.ttl:
            return value
        with self.db.read() as s:
            value = s.execute(select(User.id).where(User.token_hash.is_not(None)).limit(1)).first() is None
        self._open = (now, value)
        return value

    def from_token(self, token: str) -> Optional[Principal]:
        h = hash_token(token)
        now = time.monotonic()
        with self._lock:
            hit = self._cache.get(h)
        if hit and now - hit[0] < self.ttl:
            return hit[1]
        with self.db.read() as s:
            u = s.execute(select(User).where(User.token_hash == h)).scalar_one_or_none()
            p = Principal(u.id, u.name, u.is_admin) if u else None
        with self._lock:
            if len(self._cache) > 10000:
                self._cache.clear()
            self._cache[h] = (now, p)
        return p


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:  # a host name: it may resolve to anything
        return False


def open_bind_refusal(mode: str, host: str, auth: "Authenticator") -> Optional[str]:
    """Why `serve` must not start, or None. auto is open (everyone is the admin `local`)
    while no user exists: fine on loopback, not on an address others reach (issue 15,
    finding 10)."""
    if mode != "auto" or is_loopback(host) or not auth.open_mode():
        return None
    return (f"refusing to serve on {host} with auth=auto while no user exists: anyone who reaches it would act "
            "as the admin 'local'. Add a user first (frazil-service users add NAME --admin), or set FRAZIL_AUTH=on, "
            "or bind 127.0.0.1")
