"""``/api/policies``: an old policy.zip version is listed but not activated (409, says how)."""

from __future__ import annotations

import hashlib
import json
import shutil

from tests.server.tiny_policy import add_policy, tiny_run


def test_an_old_zip_version_is_409_with_the_convert_command(client, auth, studio):
    version = "v0001-rl-0ld0ld0l"
    folder = studio.policies.root / version
    folder.mkdir()
    for name in ("policy.zip", "config.yaml", "metrics.json"):
        shutil.copy(tiny_run() / name, folder / name)
    sha = hashlib.sha256((folder / "policy.zip").read_bytes()).hexdigest()
    (folder / "meta.json").write_text(json.dumps({"version": version, "sha256": sha}))

    assert [p["version"] for p in client.get("/api/policies").json()] == [version]
    r = client.post(f"/api/policies/{version}/activate", headers=auth)
    assert r.status_code == 409 and "avstudio policies convert" in r.json()["detail"]
    assert studio.policies.active() is None

    current = add_policy(studio, activate=False)  # a safetensors version activates as before
    r = client.post(f"/api/policies/{current}/activate", headers=auth)
    assert r.status_code == 200 and r.json()["active"] is True
