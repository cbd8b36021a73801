"""The bus credentials: Zenoh user/password logins and the trainer's policy signing key.

`avstudio serve` makes them on first start in ``<data>/credentials/`` (0700; every file 0600);
``avstudio bus credentials --out DIR`` makes the same set elsewhere (a compose volume, a
router host). What each file is for:

* ``zenoh-users.txt``: the usrpwd dictionary (``user:password`` lines) of every user. Whoever
  listens (the studio as a peer, or the router) admits only these users.
* ``studio.json`` / ``robot.json``: one login each, ``{"kind": "avstudio-<user>-credentials",
  "version": 1, "zenoh": {"user", "password"}}``; ``robot`` is the hand-off bridge's.
* ``trainer.json``: the trainer's login and its Ed25519 policy signing key, exactly
  ``{"kind": "avstudio-trainer-credentials", "version": 1, "zenoh": {"user": "trainer",
  "password": "..."}, "policy_signing_key": "<base64 of the raw 32-byte private key>"}``.
  Give this one file to the trainer service (``--credentials``).
* ``policy-signing.pub``: base64 of the raw 32-byte public key, one line: studios verify
  policy bundles with it.
* ``router.json5`` (written by ``avstudio bus credentials`` only): a ``zenohd`` config (router
  mode, the dictionary, the access control for one key prefix) for the compose router.

A set is written in a staging folder and moved into place with the dictionary last, so a
crash never leaves what looks like a whole set; an existing set is never overwritten.
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import secrets
import shutil
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path

from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from demos_store.atomic import PRIVATE, replace_durable, write_atomic

USERS = ("studio", "trainer", "robot")
DICTIONARY_FILE = "zenoh-users.txt"
PUBLIC_KEY_FILE = "policy-signing.pub"
ROUTER_CONFIG_FILE = "router.json5"
TRAINER_KIND = "avstudio-trainer-credentials"
VERSION = 1
_RAW = serialization.Encoding.Raw


class CredentialsError(ValueError):
    """A credentials file or folder that cannot be used; the message says how to fix it."""


@dataclass(frozen=True)
class Login:
    """One Zenoh usrpwd login."""

    user: str
    password: str


@dataclass(frozen=True)
class TrainerCredentials:
    """What ``trainer.json`` holds: the Zenoh login and the raw Ed25519 private key."""

    login: Login
    signing_key: bytes


def kind_of(user: str) -> str:
    return f"avstudio-{user}-credentials"


def login_file(folder: str | Path, user: str) -> Path:
    return Path(folder) / f"{user}.json"


def dictionary_path(folder: str | Path) -> Path:
    return Path(folder) / DICTIONARY_FILE


def exists(folder: str | Path) -> bool:
    return dictionary_path(folder).is_file()


def make(folder: str | Path) -> bool:
    """Make a fresh set in `folder` unless one is there; True when made.

    `folder` may exist empty (a compose volume's mount point). The files are written in a
    hidden staging folder inside it and moved up, the dictionary last: it marks a whole set.
    """
    folder = Path(folder)
    if exists(folder):
        check_folder(folder)
        return False
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    for stale in folder.glob(".making-*"):  # a crash mid-make
        shutil.rmtree(stale, ignore_errors=True)
    if any(folder.iterdir()):
        raise CredentialsError(
            f"{folder} exists but holds no {DICTIONARY_FILE}: move it away to make new "
            "bus credentials"
        )
    folder.chmod(0o700)
    staging = Path(tempfile.mkdtemp(prefix=".making-", dir=folder))  # 0700
    try:
        for name, text in _fresh_set().items():
            write_atomic(staging / name, text, mode=PRIVATE)
        for name in sorted(os.listdir(staging), key=lambda n: n == DICTIONARY_FILE):
            replace_durable(staging / name, folder / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return True


def _fresh_set() -> dict[str, str]:
    """File name -> text of a new set: random passwords and a new Ed25519 key pair."""
    logins = {user: Login(user, secrets.token_urlsafe(24)) for user in USERS}
    files = {DICTIONARY_FILE: "".join(f"{u}:{x.password}\n" for u, x in logins.items())}
    private = Ed25519PrivateKey.generate()
    raw_private = private.private_bytes(
        _RAW, serialization.PrivateFormat.Raw, serialization.NoEncryption()
    )
    raw_public = private.public_key().public_bytes(_RAW, serialization.PublicFormat.Raw)
    for user, login in logins.items():
        record: dict[str, object] = {
            "kind": kind_of(user),
            "version": VERSION,
            "zenoh": {"user": login.user, "password": login.password},
        }
        if user == "trainer":
            record["policy_signing_key"] = base64.b64encode(raw_private).decode()
        files[login_file("", user).name] = json.dumps(record, indent=2) + "\n"
    files[PUBLIC_KEY_FILE] = base64.b64encode(raw_public).decode() + "\n"
    return files


def write_router_config(
    folder: str | Path, *, prefix: str = "avstudio", router_dir: str | None = None
) -> Path:
    """(Re)write ``router.json5`` for this prefix; `router_dir` is where the router will find
    the dictionary (its mount point in compose; default: `folder` itself)."""
    from demos_store.bus_acl import router_config_json5  # the rules live with the key space

    folder = Path(folder)
    dictionary = str(Path(router_dir or folder.resolve()) / DICTIONARY_FILE)
    path = folder / ROUTER_CONFIG_FILE
    (folder / f".{ROUTER_CONFIG_FILE}.tmp").unlink(missing_ok=True)  # an older build's staging
    return write_atomic(path, router_config_json5(dictionary, prefix), mode=PRIVATE)


def check_folder(folder: str | Path) -> None:
    """Refuse a credentials folder or dictionary that others may read."""
    folder = Path(folder)
    for path in (folder, dictionary_path(folder)):
        _check_private(path)


def _check_private(path: Path) -> None:
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        raise CredentialsError(f"cannot read {path}: {exc.strerror}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise CredentialsError(
            f"{path} is readable by other users: chmod {'700' if path.is_dir() else '600'} it"
        )


def _read(path: str | Path, kind: str) -> dict:
    path = Path(path)
    _check_private(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CredentialsError(f"cannot read the credentials file {path}: {exc}") from None
    if not isinstance(data, dict) or data.get("kind") != kind:
        raise CredentialsError(f"{path} is not a credentials file of kind {kind}")
    if data.get("version") != VERSION:
        raise CredentialsError(f"{path} has version {data.get('version')!r}; this reads {VERSION}")
    zenoh = data.get("zenoh")
    if not (
        isinstance(zenoh, dict)
        and isinstance(zenoh.get("user"), str)
        and isinstance(zenoh.get("password"), str)
        and zenoh["user"]
        and zenoh["password"]
    ):
        raise CredentialsError(f"{path} holds no zenoh user and password")
    return data


def load_login(path: str | Path, user: str) -> Login:
    """The login in ``<user>.json`` (studio, robot or trainer)."""
    data = _read(path, kind_of(user))
    return Login(data["zenoh"]["user"], data["zenoh"]["password"])


def load_trainer(path: str | Path) -> TrainerCredentials:
    """``trainer.json``: its login and the decoded raw 32-byte policy signing key."""
    data = _read(path, TRAINER_KIND)
    try:
        key = base64.b64decode(str(data.get("policy_signing_key", "")), validate=True)
    except (binascii.Error, ValueError):
        key = b""
    if len(key) != 32:
        raise CredentialsError(f"{path}: policy_signing_key is not base64 of 32 raw bytes")
    return TrainerCredentials(Login(data["zenoh"]["user"], data["zenoh"]["password"]), key)
