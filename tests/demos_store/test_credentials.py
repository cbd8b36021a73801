"""Bus credentials on disk: made once, private, in the format the trainer and the studio read."""

from __future__ import annotations

import base64
import json
import stat

import pytest
import zenoh
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from demos_store import credentials
from demos_store.bus_acl import router_config_json5


def _mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_a_fresh_set_is_private_and_complete(tmp_path):
    folder = tmp_path / "data" / "credentials"
    assert credentials.make(folder) is True
    assert _mode(folder) == 0o700
    files = {p.name for p in folder.iterdir()}
    assert files == {
        "zenoh-users.txt", "studio.json", "trainer.json", "robot.json", "policy-signing.pub"
    }  # fmt: skip
    assert all(_mode(folder / name) == 0o600 for name in files)
    users = dict(line.split(":", 1) for line in (folder / "zenoh-users.txt").read_text().split())
    assert set(users) == {"studio", "trainer", "robot"}
    assert len(set(users.values())) == 3 and all(len(p) >= 24 for p in users.values())

    trainer = json.loads((folder / "trainer.json").read_text())
    assert set(trainer) == {"kind", "version", "zenoh", "policy_signing_key"}
    assert trainer["kind"] == "avstudio-trainer-credentials" and trainer["version"] == 1
    assert trainer["zenoh"] == {"user": "trainer", "password": users["trainer"]}
    loaded = credentials.load_trainer(folder / "trainer.json")
    assert loaded.login == credentials.Login("trainer", users["trainer"])
    public = base64.b64decode((folder / "policy-signing.pub").read_text().strip())
    private = Ed25519PrivateKey.from_private_bytes(loaded.signing_key)
    signature = private.sign(b"bundle")
    Ed25519PublicKey.from_public_bytes(public).verify(signature, b"bundle")  # the same pair
    studio = credentials.load_login(folder / "studio.json", "studio")
    assert studio == credentials.Login("studio", users["studio"])


def test_an_existing_set_is_kept_and_a_stray_folder_refused(tmp_path):
    folder = tmp_path / "credentials"
    credentials.make(folder)
    before = (folder / "trainer.json").read_bytes()
    assert credentials.make(folder) is False
    assert (folder / "trainer.json").read_bytes() == before
    stray = tmp_path / "other"
    stray.mkdir()
    (stray / "notes.txt").write_text("x")
    with pytest.raises(credentials.CredentialsError, match=r"holds no zenoh-users\.txt"):
        credentials.make(stray)
    assert not list(folder.glob(".making-*"))


def test_an_empty_mount_point_gets_a_set(tmp_path):
    folder = tmp_path / "volume"
    folder.mkdir(mode=0o755)
    (folder / ".making-old").mkdir()  # left by a crash mid-make
    assert credentials.make(folder) is True
    assert _mode(folder) == 0o700 and credentials.exists(folder)
    assert not list(folder.glob(".making-*"))


def test_unusable_files_are_refused_with_a_reason(tmp_path):
    folder = tmp_path / "credentials"
    credentials.make(folder)
    trainer = folder / "trainer.json"
    with pytest.raises(credentials.CredentialsError, match="not a credentials file of kind"):
        credentials.load_trainer(folder / "studio.json")
    trainer.chmod(0o644)
    with pytest.raises(credentials.CredentialsError, match="readable by other users: chmod 600"):
        credentials.load_trainer(trainer)
    trainer.chmod(0o600)
    data = json.loads(trainer.read_text())
    data["policy_signing_key"] = base64.b64encode(b"short").decode()
    trainer.write_text(json.dumps(data))
    with pytest.raises(credentials.CredentialsError, match="not base64 of 32 raw bytes"):
        credentials.load_trainer(trainer)
    with pytest.raises(credentials.CredentialsError, match="cannot read"):
        credentials.load_trainer(folder / "missing.json")
    folder.chmod(0o755)
    with pytest.raises(credentials.CredentialsError, match="chmod 700"):
        credentials.check_folder(folder)


def test_the_router_config_is_one_zenoh_accepts(tmp_path):
    folder = tmp_path / "credentials"
    credentials.make(folder)
    path = credentials.write_router_config(folder, prefix="site/a", router_dir="/credentials")
    text = path.read_text()
    config = json.loads(text.split("\n", 1)[1])
    assert config["mode"] == "router"
    assert config["transport"]["auth"]["usrpwd"] == {
        "dictionary_file": "/credentials/zenoh-users.txt"
    }
    assert config["access_control"]["default_permission"] == "deny"
    keys = {k for rule in config["access_control"]["rules"] for k in rule["key_exprs"]}
    assert all(k.startswith("site/a/") for k in keys)
    assert isinstance(zenoh.Config.from_json5(text), zenoh.Config)
    assert router_config_json5("/x", "avstudio") != router_config_json5("/x", "other")
