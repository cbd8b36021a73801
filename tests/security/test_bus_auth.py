"""Zenoh attacks on a real `avstudio serve` (a listening peer) and a real `avstudio bus router`.

Issue 13 item 1: any Zenoh peer could put a policy, forge a job record, read the store index
and fetch episode blobs. Now the studio admits only the users of its credentials dictionary
and applies access control per user (demos_store/bus_acl.py). Every refusal below has its
positive control: the same act with the credentials that may do it works, so each test can
fail.
"""

from __future__ import annotations

import json
import queue
import signal
import stat
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
import zenoh

from demos_store import credentials
from demos_store.bus import BusConfig, BusRefusedError, free_endpoint, open_session
from tests.closed_loop_support import REPO, StudioProcess
from tests.polling import wait_for

P = "avstudio"
DOWN = [0.0, 0.0, -1.0, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    """The studio, listening on a free loopback endpoint, with one accepted demo."""
    with StudioProcess(tmp_path_factory.mktemp("bus-auth") / "studio", free_endpoint()) as s:
        s.demo_id = s.record_demo([DOWN] * 4)
        yield s


def _login(studio: StudioProcess, user: str) -> credentials.Login:
    return credentials.load_login(credentials.login_file(studio.credentials, user), user)


def _client(endpoint: str, login: credentials.Login | None) -> zenoh.Session:
    return open_session(BusConfig(mode="client", connect=[endpoint], login=login))


def _peer(endpoint: str) -> zenoh.Session:
    """What an attacker on the host starts: a peer opens anyway and retries in the background."""
    return open_session(BusConfig(mode="peer", connect=[endpoint]))


def _replies(session: zenoh.Session, selector: str) -> list[zenoh.Sample]:
    replies = session.get(selector, consolidation=zenoh.ConsolidationMode.NONE, timeout=2.0)
    return [r.ok for r in replies if r.ok is not None]


def _store_uid(session: zenoh.Session) -> str:
    tokens = wait_for(
        lambda: [r.ok for r in session.liveliness().get(f"{P}/@demos/*", timeout=2.0) if r.ok],
        timeout=30.0,
        what="the studio's store token",
    )
    return str(tokens[0].key_expr).rsplit("/", 1)[-1]


def _forge_progress(session: zenoh.Session, job_id: str) -> None:
    status = {"job_id": job_id, "status": "done", "method": "rl", "updated_at": 1e12}
    session.put(f"{P}/train/progress/{job_id}", json.dumps(status).encode())


def _job_known(studio: StudioProcess, job_id: str) -> bool:
    return studio.client.get(f"/api/train/{job_id}").status_code == 200


def _policy_heard(studio: StudioProcess, version: str) -> bool:
    """The studio's log names every bundle that reached it (and was refused: no signature)."""
    return f"policy '{version}' from the bus refused" in studio.log_tail(400)


def _put_policy(session: zenoh.Session, version: str) -> None:
    meta = {"version": version, "sha256": uuid.uuid4().hex}
    session.put(f"{P}/policy/{version}", b"not a bundle", attachment=json.dumps(meta).encode())


def test_the_credentials_are_private_and_no_password_is_printed(studio):
    folder = studio.credentials
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in folder.iterdir())
    log = studio.log_tail(10_000)
    assert f"avstudio trainer-service --credentials {folder / 'trainer.json'}" in log  # once made
    passwords = [
        line.split(":", 1)[1] for line in credentials.dictionary_path(folder).read_text().split()
    ]
    assert len(passwords) == 3 and not [p for p in passwords if p in log]
    assert json.loads((folder / "trainer.json").read_text())["policy_signing_key"] not in log


def test_a_client_without_credentials_or_with_a_wrong_password_is_refused(studio):
    with pytest.raises(BusRefusedError, match="admits only users with credentials"):
        _client(studio.endpoint, None)
    wrong = credentials.Login("trainer", "not-the-password")
    with pytest.raises(BusRefusedError, match="refused user 'trainer'"):
        _client(studio.endpoint, wrong)
    with pytest.raises(BusRefusedError):  # a user the dictionary does not have
        _client(studio.endpoint, credentials.Login("mallory", _login(studio, "trainer").password))
    _client(studio.endpoint, _login(studio, "trainer")).close()  # control: the right login


def test_an_unauthenticated_peer_reads_nothing(studio):
    trainer = _client(studio.endpoint, _login(studio, "trainer"))
    attacker = _peer(studio.endpoint)
    try:
        uid = _store_uid(trainer)  # control: the trainer sees the store and reads it
        index = _replies(trainer, f"{P}/@demos/{uid}/index?after=0")
        assert studio.demo_id in [e["id"] for e in json.loads(index[0].payload.to_bytes())]
        blobs = _replies(trainer, f"{P}/@demos/{uid}/episodes?ids={studio.demo_id}")
        assert len(blobs) == 1 and len(blobs[0].payload.to_bytes()) > 100

        assert list(attacker.liveliness().get(f"{P}/@demos/*", timeout=2.0)) == []
        assert _replies(attacker, f"{P}/@demos/*/index?after=0") == []
        assert _replies(attacker, f"{P}/@demos/{uid}/episodes?ids={studio.demo_id}") == []
        assert _replies(attacker, "@/**") == []  # nor the admin space
    finally:
        attacker.close()
        trainer.close()


def test_an_unauthenticated_peer_sees_no_demos(studio):
    trainer = _client(studio.endpoint, _login(studio, "trainer"))
    attacker = _peer(studio.endpoint)
    heard: queue.Queue = queue.Queue()
    stolen: queue.Queue = queue.Queue()
    subs = [
        trainer.declare_subscriber(f"{P}/demos/**", lambda s: heard.put(str(s.key_expr))),
        attacker.declare_subscriber(f"{P}/**", lambda s: stolen.put(str(s.key_expr))),
    ]
    try:
        _store_uid(trainer)  # the trainer's routes are in place
        episode_id = studio.record_demo([DOWN] * 3, operator="bus-auth")
        keys: set[str] = set()

        def arrived() -> bool:
            while not heard.empty():
                keys.add(heard.get_nowait())
            return f"{P}/demos/vr/{episode_id}" in keys

        wait_for(arrived, timeout=60.0, what="the accepted demo at the trainer")  # control
        assert stolen.empty(), stolen.get_nowait()
    finally:
        for sub in subs:
            sub.undeclare()
        attacker.close()
        trainer.close()


def test_an_unauthenticated_peer_puts_no_job_status_and_no_policy(studio):
    attacker = _peer(studio.endpoint)
    trainer = _client(studio.endpoint, _login(studio, "trainer"))
    forged, genuine = f"forged-{uuid.uuid4().hex[:8]}", f"control-{uuid.uuid4().hex[:8]}"
    try:
        for _ in range(20):
            _forge_progress(attacker, forged)
            _put_policy(attacker, forged)
        # control: the trainer's login may put both, and the studio takes them in
        wait_for(
            lambda: _forge_progress(trainer, genuine) or _job_known(studio, genuine),
            timeout=30.0,
            what="the trainer's job status reaching the studio",
        )
        wait_for(
            lambda: _put_policy(trainer, genuine) or _policy_heard(studio, genuine),
            timeout=30.0,
            what="the trainer's policy put reaching the studio",
        )
        assert not _job_known(studio, forged)
        assert not _policy_heard(studio, forged)
        assert studio.get("/api/policies") == []  # the control was refused too: unsigned
    finally:
        trainer.close()
        attacker.close()


def test_the_studio_login_may_not_act_as_the_trainer(studio):
    """A second studio (or anyone holding studio.json) cannot put policies or job statuses,
    read the store, nor answer as the trainer service."""
    other = _client(studio.endpoint, _login(studio, "studio"))
    trainer = _client(studio.endpoint, _login(studio, "trainer"))
    forged = f"forged-{uuid.uuid4().hex[:8]}"
    try:
        for _ in range(20):
            _forge_progress(other, forged)
            _put_policy(other, forged)
        uid = _store_uid(trainer)
        assert _replies(other, f"{P}/@demos/{uid}/index?after=0") == []
        assert _replies(trainer, f"{P}/@demos/{uid}/index?after=0")  # control
        genuine = f"control-{uuid.uuid4().hex[:8]}"
        wait_for(
            lambda: _forge_progress(trainer, genuine) or _job_known(studio, genuine),
            timeout=30.0,
            what="the trainer's job status reaching the studio",
        )
        assert not _job_known(studio, forged)
        assert not _policy_heard(studio, forged)
    finally:
        trainer.close()
        other.close()


def _service(session: zenoh.Session, asked: queue.Queue) -> list:
    """A stand-in trainer service: it queues every job it is asked to take."""

    def on_job(query: zenoh.Query) -> None:
        job_id = str(query.key_expr).rsplit("/", 1)[-1]
        asked.put(job_id)
        status = {"job_id": job_id, "status": "queued", "method": "rl", "updated_at": 1.0}
        query.reply(query.key_expr, json.dumps(status).encode())

    return [
        session.declare_queryable(f"{P}/train/jobs/*", on_job, complete=True),
        session.liveliness().declare_token(f"{P}/@train/service"),
    ]


def test_only_the_trainer_login_answers_as_the_service(studio):
    for user, answered in (("studio", False), ("trainer", True)):  # the trainer: the control
        session = _client(studio.endpoint, _login(studio, user))
        asked: queue.Queue = queue.Queue()
        entities = _service(session, asked)
        try:
            r = studio.post("/api/train", json={"method": "rl", "steps": 2048})
            assert (r.status_code < 300) is answered, (user, r.status_code, r.text)
            assert asked.empty() is not answered, user
        finally:
            for entity in entities:
                entity.undeclare()
            session.close()


# -- the router ------------------------------------------------------------------------------
@pytest.fixture
def router(tmp_path):
    folder = tmp_path / "credentials"
    assert credentials.make(folder)
    endpoint = free_endpoint()
    process = subprocess.Popen(
        [sys.executable, "-m", "server.bus_cli", "router", "--listen", endpoint,
         "--credentials", str(folder)],
        stdout=subprocess.PIPE, text=True, cwd=REPO,
    )  # fmt: skip
    try:
        ready = json.loads(process.stdout.readline())
        assert ready["ready"] and ready["authenticated"] is True
        yield endpoint, folder
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(10)


def _logins(folder: Path) -> dict[str, credentials.Login]:
    return {
        u: credentials.load_login(credentials.login_file(folder, u), u) for u in credentials.USERS
    }


def test_the_router_admits_only_its_users_and_routes_by_their_rights(router):
    endpoint, folder = router
    logins = _logins(folder)
    with pytest.raises(BusRefusedError):
        _client(endpoint, None)
    with pytest.raises(BusRefusedError):
        _client(endpoint, credentials.Login("studio", "wrong"))
    # listeners and senders are separate sessions: a session's own puts reach its own
    # subscribers without the router
    users = ("studio", "trainer", "robot", "studio", "trainer")
    studio, trainer, robot, studio_tx, trainer_tx = (_client(endpoint, logins[u]) for u in users)
    attacker = _peer(endpoint)
    heard: dict[str, list[str]] = {"studio": [], "trainer": [], "robot": [], "attacker": []}
    subs = [
        studio.declare_subscriber(f"{P}/train/progress/*", _keep(heard["studio"])),
        trainer.declare_subscriber(f"{P}/demos/**", _keep(heard["trainer"])),
        robot.declare_subscriber(f"{P}/robot/**", _keep(heard["robot"])),
        attacker.declare_subscriber(f"{P}/**", _keep(heard["attacker"])),
    ]

    def delivered(session: zenoh.Session, key: str, name: str) -> bool:
        session.put(key, b"{}")
        return key in heard[name]

    try:
        for _ in range(10):  # refusals first, the controls after them
            studio_tx.put(f"{P}/train/progress/forged-by-studio", b"{}")
            studio_tx.put(f"{P}/policy/forged-by-studio", b"{}")
            trainer_tx.put(f"{P}/demos/vr/forged-by-trainer", b"x")
            attacker.put(f"{P}/demos/vr/forged-by-peer", b"x")
            attacker.put(f"{P}/train/progress/forged-by-peer", b"x")
        # controls: each right works through the router
        wait_for(lambda: delivered(studio_tx, f"{P}/demos/vr/a1", "trainer"), what="a demo")
        wait_for(lambda: delivered(trainer_tx, f"{P}/train/progress/j1", "studio"), what="status")
        wait_for(lambda: delivered(studio_tx, f"{P}/robot/tcp_target", "robot"), what="hand-off")
        for name in ("studio", "trainer", "robot"):
            assert not [k for k in heard[name] if "forged" in k], name
        assert not [k for k in heard["attacker"] if "forged-by-peer" not in k]  # its own only
        assert set(heard["robot"]) == {f"{P}/robot/tcp_target"}
        assert _replies(robot, f"{P}/@demos/*/index") == []
    finally:
        for sub in subs:
            sub.undeclare()
        for session in (attacker, trainer_tx, studio_tx, robot, trainer, studio):
            session.close()


def _keep(into: list[str]):
    return lambda sample: into.append(str(sample.key_expr))
