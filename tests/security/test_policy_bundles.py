"""Policy bundles from the bus: only the trainer's signed safetensors bundles are accepted.

A real studio (`server.core.studio.Studio` on a real Zenoh peer session, the trainer's public key in
``<data>/credentials/policy-signing.pub``) follows ``avstudio/policy/*``. Another real Zenoh
session, playing an attacker on the bus, puts bundles there: an SB3 zip whose pickle would
create a file when loaded, an unsigned bundle, one signed with the attacker's own key, and a
genuine one changed after signing. Each is refused and logged, no version is added, the active
one stays, and the payload's file never appears, not even after the studio's viser preview
cache loads the active policy. A bundle the trainer really signed is accepted and activated.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import logging
import pickle
import zipfile
from pathlib import Path

import pytest

from demos_store.bus import BusConfig, free_endpoint, open_session
from server.core.preview import PolicyCache
from tests.keys import keypair, write_key_files
from tests.polling import wait_for
from tests.server.conftest import make_studio
from tests.trainer.reach_env import ENV_ID
from tests.trainer.support import small_config
from trainer.policies import PolicyRegistry
from trainer.train import load_model, train


class _Payload:
    """Unpickling this opens (creates) a file: what a hostile `:serialized:` entry can do."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def hostile_sb3_zip(genuine_zip: Path, marker: Path) -> bytes:
    """A real SB3 policy.zip whose `policy_class` entry unpickles to `open(marker, "w")`."""
    out = io.BytesIO()
    with zipfile.ZipFile(genuine_zip) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "data":
                fields = json.loads(data)
                payload = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
                fields["policy_class"] = {":type:": "<class 'type'>", ":serialized:": payload}
                data = json.dumps(fields).encode()
            dst.writestr(info, data)
    return out.getvalue()


def rezip(bundle: bytes, change) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(bundle)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            for name, data in change(info.filename, src.read(info)):
                dst.writestr(name, data)
    return out.getvalue()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two finished runs of the reach env (two genuine policies), ≈ 2 s each."""
    out = []
    for seed in (0, 1):
        run = tmp_path_factory.mktemp(f"run{seed}")
        config = small_config("rl", steps=512, seed=seed)
        train(config, env=ENV_ID, out_dir=run, progress_bar=False, torch_threads=1)
        out.append(run)
    return out


@pytest.fixture
def bus(tmp_path):
    """(studio, attacker session, trainer key pair): the studio follows policies on a peer."""
    private, public = keypair()
    data = tmp_path / "studio"
    write_key_files(data, private, public)
    endpoint = free_endpoint()
    session = open_session(BusConfig(listen=[endpoint]))
    studio = make_studio(data)
    studio.attach_bus(session)
    attacker = open_session(BusConfig(mode="client", connect=[endpoint]))
    yield studio, attacker, (private, public)
    attacker.close()
    studio.close()
    session.close()


def put(session, version: str, bundle: bytes) -> None:
    meta = {"version": version, "sha256": f"{len(bundle):064x}"}
    session.put(f"avstudio/policy/{version}", bundle, attachment=json.dumps(meta).encode())


def refusals(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if "from the bus refused" in r.getMessage()]


def test_hostile_bundles_are_refused_and_a_signed_one_is_accepted(bus, runs, tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="trainer.service_client")
    studio, attacker, (private, _) = bus
    trainer = PolicyRegistry(tmp_path / "trainer")  # what the trainer service holds
    first = trainer.add_run(runs[0])

    put(attacker, first.version, trainer.bundle(first.version, private))  # the real trainer's
    assert (
        wait_for(studio.policies.active, what="the signed bundle active").version == first.version
    )

    # the payload is live: SB3's own loader runs it (so this test can fail)
    control, control_zip = tmp_path / "control-marker", tmp_path / "hostile.zip"
    control_zip.write_bytes(hostile_sb3_zip(runs[0] / "policy.zip", control))
    with contextlib.suppress(Exception):
        load_model(control_zip)
    assert control.exists()

    marker = tmp_path / "pwned"
    hostile = hostile_sb3_zip(runs[0] / "policy.zip", marker)
    second = trainer.add_run(runs[1])
    genuine = trainer.bundle(second.version, private)
    old_style = rezip(  # the pre-safetensors bundle: policy.zip + config, metrics, meta
        genuine,
        lambda n, d: [("policy.zip", hostile)] if n == "policy.safetensors"
        else [] if n in ("policy.json", "signature.json") else [(n, d)],
    )  # fmt: skip
    attacks = {
        "pickle zip (old bundle form)": old_style,
        "pickle zip beside signed files": rezip(
            genuine, lambda n, d: [(n, d)] + ([("policy.zip", hostile)] if n == "meta.json" else [])
        ),
        "pickle zip as the weights": rezip(
            genuine, lambda n, d: [(n, hostile if n == "policy.safetensors" else d)]
        ),
        "unsigned": rezip(genuine, lambda n, d: [] if n == "signature.json" else [(n, d)]),
        "foreign key": trainer.bundle(second.version, keypair()[0]),
        "tampered": rezip(
            genuine, lambda n, d: [(n, d + b"# changed\n" if n == "config.yaml" else d)]
        ),
    }  # fmt: skip
    for n, (name, bundle) in enumerate(attacks.items(), start=1):
        put(attacker, second.version, bundle)
        wait_for(lambda n=n: len(refusals(caplog)) >= n, what=f"the {name} bundle refused")
        assert studio.policies.versions() == [first.version], name
        assert studio.policies.active().version == first.version, name
    messages = refusals(caplog)
    assert "policy.zip" in messages[0] and "policy.zip" in messages[1]
    assert "signed by key" in messages[2] or "changed after" in messages[2]
    assert "unsigned" in messages[3] and "signed by key" in messages[4]
    assert "changed after it was signed" in messages[5]

    PolicyCache(studio.policies).get()  # what a viser tab does with the active policy
    studio.policies.load()
    assert not marker.exists()

    put(attacker, second.version, genuine)  # signed by the trainer: accepted, newer, active
    assert wait_for(
        lambda: (a := studio.policies.active()) and a.version == second.version and a,
        what="the second signed bundle active",
    )
    assert not marker.exists()


def test_a_studio_without_the_trainer_key_accepts_no_bus_policy(runs, tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="trainer.service_client")
    private, _ = keypair()
    endpoint = free_endpoint()
    session = open_session(BusConfig(listen=[endpoint]))
    studio = make_studio(tmp_path / "studio")  # no credentials/policy-signing.pub
    studio.attach_bus(session)
    trainer = PolicyRegistry(tmp_path / "trainer")
    info = trainer.add_run(runs[0])
    peer = open_session(BusConfig(mode="client", connect=[endpoint]))
    try:
        received = []
        studio.training.on_policy(lambda bundle, meta: received.append(meta))
        put(peer, info.version, trainer.bundle(info.version, private))
        wait_for(lambda: received, what="the bundle delivered to the studio")
        assert studio.policies.versions() == [] and studio.policies.active() is None
        warnings = [r.getMessage() for r in caplog.records if "policies from the bus" in r.msg]
        assert len(warnings) == 1 and "no trusted policy signing key" in warnings[0]
    finally:
        peer.close()
        studio.close()
        session.close()
