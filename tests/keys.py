"""Ed25519 key pairs for tests, and the two key files as `demos_store.credentials` writes them."""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path

from trainer.signing import PUBLIC_KEY_FILE, TRAINER_CREDENTIALS_FILE, new_keypair

keypair = new_keypair  # a fresh (raw private key, raw public key)


def write_key_files(data_dir: Path, private: bytes, public: bytes) -> tuple[Path, Path]:
    """`credentials/trainer.json` (0600) and `credentials/policy-signing.pub` under data_dir."""
    folder = data_dir / "credentials"
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    creds = data_dir / TRAINER_CREDENTIALS_FILE
    record = {
        "kind": "avstudio-trainer-credentials",
        "version": 1,
        "zenoh": {"user": "trainer", "password": "test-password"},
        "policy_signing_key": base64.b64encode(private).decode(),
    }
    creds.write_text(json.dumps(record))
    os.chmod(creds, 0o600)
    pub = data_dir / PUBLIC_KEY_FILE
    pub.write_text(base64.b64encode(public).decode() + "\n")
    return creds, pub
