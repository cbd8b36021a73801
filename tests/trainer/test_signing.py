"""trainer.signing: Ed25519 signatures and the two key files the bus helper writes."""

from __future__ import annotations

import json

import pytest

from tests.keys import keypair, write_key_files
from trainer.signing import (
    BadSignatureError,
    SigningError,
    load_public_key,
    load_signing_key,
    public_key_of,
    sign,
    verify,
)


def test_a_signature_verifies_only_for_its_data_and_key():
    private, public = keypair()
    signature = sign(b"bundle manifest", private)
    verify(b"bundle manifest", signature, public)
    assert public_key_of(private) == public
    with pytest.raises(BadSignatureError):
        verify(b"bundle manifest!", signature, public)
    with pytest.raises(BadSignatureError):
        verify(b"bundle manifest", signature, keypair()[1])
    with pytest.raises(BadSignatureError, match="64 bytes"):
        verify(b"bundle manifest", signature[:10], public)
    with pytest.raises(SigningError, match="32 raw bytes"):
        sign(b"x", b"short")


def test_key_files_read_back_and_bad_ones_are_named(tmp_path):
    private, public = keypair()
    creds, pub = write_key_files(tmp_path, private, public)
    assert load_signing_key(creds) == private and load_public_key(pub) == public

    with pytest.raises(SigningError, match="cannot read"):
        load_public_key(tmp_path / "missing.pub")
    pub.write_text("not base64 !!")
    with pytest.raises(SigningError, match="not base64"):
        load_public_key(pub)
    creds.write_text(json.dumps({"kind": "something else"}))
    with pytest.raises(SigningError, match="not a trainer credentials file"):
        load_signing_key(creds)
    creds.write_text(json.dumps({"kind": "avstudio-trainer-credentials", "version": 1}))
    with pytest.raises(SigningError, match="no policy_signing_key"):
        load_signing_key(creds)
