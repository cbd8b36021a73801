"""Ed25519 signatures for policy bundles, and the key files the bus helper writes.

The trainer service signs every bundle it publishes with its private key; a studio accepts a
bundle only when it verifies against the trainer's public key. Keys travel as raw 32-byte
Ed25519 keys, base64-encoded in the files `demos_store.credentials` writes:

    <data>/credentials/trainer.json         (0600) {"kind": "avstudio-trainer-credentials",
                                            "version": 1, "zenoh": {...},
                                            "policy_signing_key": "<base64 raw private key>"}
    <data>/credentials/policy-signing.pub   base64 of the raw public key, one line
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from trainer.errors import TrainerError

KEY_BYTES = 32
SIGNATURE_BYTES = 64
CREDENTIALS_KIND = "avstudio-trainer-credentials"
PUBLIC_KEY_FILE = Path("credentials") / "policy-signing.pub"
TRAINER_CREDENTIALS_FILE = Path("credentials") / "trainer.json"
_RAW = serialization.Encoding.Raw


class SigningError(TrainerError, ValueError):
    """A key or signature that cannot be used; the message says which and why."""


class BadSignatureError(SigningError):
    """The signature does not match the data under this public key."""


def _key(raw: bytes, what: str) -> bytes:
    if not isinstance(raw, bytes | bytearray) or len(raw) != KEY_BYTES:
        raise SigningError(f"an Ed25519 {what} is {KEY_BYTES} raw bytes")
    return bytes(raw)


def sign(data: bytes, private_key_raw: bytes) -> bytes:
    """The 64-byte Ed25519 signature of `data`."""
    return Ed25519PrivateKey.from_private_bytes(_key(private_key_raw, "private key")).sign(data)


def verify(data: bytes, signature: bytes, public_key_raw: bytes) -> None:
    """Return if `signature` is `data` signed by that key, else raise `BadSignatureError`."""
    key = Ed25519PublicKey.from_public_bytes(_key(public_key_raw, "public key"))
    if not isinstance(signature, bytes | bytearray) or len(signature) != SIGNATURE_BYTES:
        raise BadSignatureError(f"an Ed25519 signature is {SIGNATURE_BYTES} bytes")
    try:
        key.verify(bytes(signature), data)
    except InvalidSignature:
        raise BadSignatureError("the signature does not match") from None


def new_keypair() -> tuple[bytes, bytes]:
    """A fresh (raw private key, raw public key); the key files come from
    `demos_store.credentials`, this is for tests, benchmarks and that module."""
    private = Ed25519PrivateKey.generate()
    raw = private.private_bytes(_RAW, serialization.PrivateFormat.Raw, serialization.NoEncryption())
    return raw, public_key_of(raw)


def public_key_of(private_key_raw: bytes) -> bytes:
    """The raw public key that belongs to a raw private key."""
    private = Ed25519PrivateKey.from_private_bytes(_key(private_key_raw, "private key"))
    return private.public_key().public_bytes(_RAW, serialization.PublicFormat.Raw)


def key_id(public_key_raw: bytes) -> str:
    """A short name for a public key in messages and logs (not a secret, not a check)."""
    return hashlib.sha256(bytes(public_key_raw)).hexdigest()[:16]


def _b64_key(text: object, what: str) -> bytes:
    try:
        raw = base64.b64decode(str(text).strip(), validate=True)
    except (binascii.Error, ValueError):
        raise SigningError(f"the {what} is not base64") from None
    return _key(raw, what)


def load_public_key(path: str | Path) -> bytes:
    """The raw public key in a `policy-signing.pub` file (base64, one line)."""
    try:
        text = Path(path).read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise SigningError(f"cannot read the policy signing public key {path}: {exc}") from None
    return _b64_key(text, "public key")


def load_signing_key(path: str | Path) -> bytes:
    """The raw private key (`policy_signing_key`) of a trainer credentials file."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SigningError(f"cannot read the trainer credentials {path}: {exc}") from None
    if not isinstance(data, dict) or data.get("kind") != CREDENTIALS_KIND:
        raise SigningError(f"{path} is not a trainer credentials file (kind {CREDENTIALS_KIND})")
    if "policy_signing_key" not in data:
        raise SigningError(f"{path} holds no policy_signing_key")
    return _b64_key(data["policy_signing_key"], "private key")
