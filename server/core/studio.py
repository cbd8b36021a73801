"""The studio: the store, the operator sessions, the bus and the URLs, in one object.

`Studio` is what the REST routes, the viser frontend and the XR socket share. It owns the
`DemoStore` in the data directory, the token, the policy registry, the training jobs, the live
sessions (one env and control loop each) and, when started with a bus, the Zenoh publisher
that puts accepted demos on ``{prefix}/demos/{mode}/{id}`` and the trainer service's client
(`training`): jobs go to the service, their statuses come back into `jobs`, and every policy
the service publishes is added to `policies` and activated (hot reload), after which the
policy listeners (the viser tabs' previews) are told.
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import socket
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from demos_store import ClaimError, DemoStore, EpisodeFilter
from server.core.errors import Conflict, Invalid, NotFound
from server.core.inference import InferenceRunner
from server.core.jobs import JobStore
from server.core.scenes import env_for_snapshot, load_snapshot
from server.core.session import Session
from server.core.tab_sessions import DEFAULT_GRACE_S, TabSessions
from trainer.policies import PolicyRegistry
from trainer.signing import PUBLIC_KEY_FILE, SigningError, load_public_key
from twin.env import BinPickingEnv

if TYPE_CHECKING:  # for annotations only: the client pulls in torch (seconds)
    from demos_store.stream import EpisodePublisher
    from trainer.service_client import TrainingClient

log = logging.getLogger("avstudio.studio")
VERSION = "0.1.0"
REPO = Path(__file__).resolve().parents[2]


@dataclass
class StudioConfig:
    """How a studio runs (``avstudio serve`` flags map onto these)."""

    data_dir: Path = Path("data")
    host: str = "127.0.0.1"
    api_port: int = 8000
    viser_port: int | None = 8080  # viser's internal port on 127.0.0.1; None: no viser
    token: str | None = None
    tls: bool = False
    cert: Path | None = None
    key: Path | None = None
    max_upload_mb: float = 200.0
    env_options: dict[str, Any] = field(default_factory=dict)
    rate_hz: float | None = None  # control loop rate; default 1 / control_dt (25 Hz)
    max_sessions: int = 32
    webui_dir: Path = REPO / "webui"
    public_host: str | None = None  # host name put in URLs (default: host, or this machine)
    train_timeout_s: float = 10.0  # how long POST /api/train waits for the trainer service
    tab_grace_s: float = DEFAULT_GRACE_S  # a session opened for a tab closes this long after it


def resolve_token(data_dir: Path, given: str | None) -> tuple[str, bool]:
    """(token, newly generated): --token, else AVSTUDIO_TOKEN, else <data>/token (made once)."""
    token = given or os.environ.get("AVSTUDIO_TOKEN")
    if token:
        return token.strip(), False
    path = data_dir / "token"
    if path.is_file() and path.read_text().strip():
        return path.read_text().strip(), False
    token = secrets.token_urlsafe(24)
    data_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as handle:
        handle.write(token + "\n")
    return token, True


class Studio:
    def __init__(
        self,
        config: StudioConfig,
        *,
        store: DemoStore | None = None,
        clock: Callable[[], float] | None = None,  # monotonic seconds; tests move it
    ) -> None:
        self.config = config
        self.data_dir = Path(config.data_dir)
        self.store = store or DemoStore(self.data_dir)
        self.token, self.token_is_new = resolve_token(self.data_dir, config.token)
        self.jobs = JobStore(self.data_dir / "jobs")
        self.sessions: dict[str, Session] = {}
        # sessions opened for a browser tab close when it is gone (server.core.tab_sessions)
        self.tabs = TabSessions(
            self.close_session, grace_s=config.tab_grace_s, clock=clock or time.monotonic
        )
        self._lock = threading.Lock()
        self._reserved = 0  # session slots taken by creates still building their env
        self.bus = None  # zenoh.Session, set by attach_bus
        self.publisher: EpisodePublisher | None = None
        self.prefix = "avstudio"
        self.viser = None  # server.viser.app.ViserFrontend, set by its constructor
        self.viser_port: int | None = config.viser_port
        self._policies = None
        self.handoff = None  # server.core.handoff.TcpTargetPublisher: every session step to a robot
        self._inference = None
        self.training: TrainingClient | None = None  # set by attach_bus
        self._policy_listeners: list = []

    # -- URLs ----------------------------------------------------------------------------
    @property
    def url_host(self) -> str:
        if self.config.public_host:
            return self.config.public_host
        host = self.config.host
        if host in ("0.0.0.0", "::", ""):
            try:
                return socket.gethostbyname(socket.gethostname())
            except OSError:
                return "localhost"
        return "localhost" if host == "127.0.0.1" else host

    @property
    def api_url(self) -> str:
        scheme = "https" if self.config.tls else "http"
        return f"{scheme}://{self.url_host}:{self.config.api_port}"

    def viser_url(self, session_id: str | None = None) -> str | None:
        """viser's page as the API port serves it (``server.web.viser_proxy``: behind the token
        cookie); viser itself listens on 127.0.0.1:``viser_port`` only."""
        if self.viser_port is None:
            return None
        base = f"{self.api_url}/viser/"
        return f"{base}?session={session_id}" if session_id else base

    def xr_url(self, session_id: str) -> str:
        return f"{self.api_url}/xr.html?session={session_id}"

    # -- bus -----------------------------------------------------------------------------
    def attach_bus(self, session, prefix: str = "avstudio") -> None:
        """Publish accepted demos (and serve catch-up queries) on this Zenoh session."""
        # here, not at the top: the training client pulls in torch (seconds), and a studio
        # without a bus needs neither
        from demos_store.stream import EpisodePublisher
        from trainer.service_client import TrainingClient

        self.bus, self.prefix = session, prefix
        self.publisher = EpisodePublisher(session, self.store, prefix=prefix)
        training = TrainingClient(session, prefix, timeout_s=self.config.train_timeout_s)
        self.training = training
        self.jobs.follow(training)
        # hot reload: add + activate newer ones, if trainer-signed
        training.follow_into(self.policies, public_key=self._policy_public_key())
        training.on_policy(lambda _bundle, _meta: self.policy_changed())

    def _policy_public_key(self) -> bytes | None:
        """The trainer's policy signing key (``credentials/policy-signing.pub``), or None:
        then no policy from the bus is accepted (``follow_into`` logs that once)."""
        path = self.data_dir / PUBLIC_KEY_FILE
        if not path.exists():
            return None
        try:
            return load_public_key(path)
        except SigningError as exc:
            log.warning("policy signing key unusable: %s", exc)
            return None

    def on_review(self, episode_id: str, status: str) -> None:
        """After an accept/reject in the studio: tell the bus (accepted demos go out whole)."""
        if self.publisher is None:
            return
        try:
            if status == "accepted":
                self.publisher.publish_stored(episode_id)
            else:
                self.publisher.publish_review(episode_id)
        except Exception:  # the bus must never break a review
            log.exception("could not publish the review of %s", episode_id)

    def publish_json(self, key: str, payload: bytes) -> None:
        if self.bus is not None:
            try:
                self.bus.put(f"{self.prefix}/{key}", payload)
            except Exception:
                log.exception("could not put %s on the bus", key)

    # -- policies ------------------------------------------------------------------------
    @property
    def policies(self):
        """The `trainer.policies.PolicyRegistry` under ``<data>/policies`` (made on first use)."""
        if self._policies is None:
            self._policies = PolicyRegistry(self.data_dir / "policies")
        return self._policies

    def add_policy_listener(self, listener) -> None:
        """``listener(version | None)`` whenever a policy arrives or another one is activated."""
        self._policy_listeners.append(listener)

    def remove_policy_listener(self, listener) -> None:
        with contextlib.suppress(ValueError):
            self._policy_listeners.remove(listener)

    def policy_changed(self) -> None:
        version = self.active_policy()
        for listener in list(self._policy_listeners):
            try:
                listener(version)
            except Exception:
                log.exception("policy listener failed")

    def submit_training(self, request: dict[str, Any]) -> dict[str, Any]:
        """Queue a job on the trainer service (see `server.core.jobs.JobStore.submit`)."""
        return self.jobs.submit(self.training, request)

    def cancel_training(self, job_id: str) -> dict[str, Any]:
        """Cancel a queued or running job (see `server.core.jobs.JobStore.cancel`)."""
        return self.jobs.cancel(self.training, job_id)

    @property
    def inference(self):
        """The `server.core.inference.InferenceRunner` (made on first use)."""
        if self._inference is None:
            with self._lock:
                if self._inference is None:
                    self._inference = InferenceRunner(self)
        return self._inference

    def active_policy(self) -> str | None:
        registry = self.policies
        info = registry.active() if registry is not None else None
        return info.version if info is not None else None

    # -- sessions ------------------------------------------------------------------------
    def make_env(self, snapshot=None) -> BinPickingEnv:
        if snapshot is None:
            return BinPickingEnv(**self.config.env_options)
        return env_for_snapshot(snapshot)

    def scene_snapshot(self, scene_id: str):
        blob, _ = self.store.get_scene(scene_id)
        return load_snapshot(blob)

    def create_session(
        self,
        *,
        mode: str,
        operator: str,
        input_device: str = "keyboard",
        seed: int | None = None,
        fault_id: str | None = None,
        claim_token: str | None = None,
        scene_id: str | None = None,
        close_with_tab: bool = False,
    ) -> Session:
        """A VR session (random scene, or a stored one) or an AV session (a fault's scene).

        AV from a fault: pass the ``claim_token`` from ``POST /api/faults/{id}/claim``, or none
        and the session claims the fault for ``operator`` (409 when someone else holds it).
        ``close_with_tab``: closed once no tab has shown it for ``tab_grace_s``.
        """
        self._reserve_slot()  # under the lock, before the slow env build (no race past the cap)
        try:
            session = self._build_session(
                mode=mode,
                operator=operator,
                input_device=input_device,
                seed=seed,
                fault_id=fault_id,
                claim_token=claim_token,
                scene_id=scene_id,
            )
        except BaseException:
            with self._lock:
                self._reserved -= 1
            raise
        with self._lock:
            self._reserved -= 1
            self.sessions[session.id] = session
        if close_with_tab:
            self.tabs.watch(session.id)
        return session

    def _reserve_slot(self) -> None:
        with self._lock:
            if len(self.sessions) + self._reserved >= self.config.max_sessions:
                raise Conflict(
                    f"the studio runs at most {self.config.max_sessions} sessions: close one"
                )
            self._reserved += 1

    def _build_session(
        self,
        *,
        mode: str,
        operator: str,
        input_device: str,
        seed: int | None,
        fault_id: str | None,
        claim_token: str | None,
        scene_id: str | None,
    ) -> Session:
        claimed_here = False
        if mode == "av":
            if fault_id is None and scene_id is None:
                raise Invalid("an AV session needs a fault_id (or a scene_id)")
            if fault_id is not None:
                fault = self.store.faults.get(fault_id)  # 404 for an unknown fault
                if fault.scene_id is None:
                    raise Conflict(f"fault {fault_id} has no scene snapshot to load")
                if scene_id is not None and scene_id != fault.scene_id:
                    raise Invalid(f"fault {fault_id} belongs to scene {fault.scene_id}")
                scene_id = fault.scene_id
                if claim_token is None:
                    claim_token = self.store.faults.claim(fault_id, operator).token
                    claimed_here = True
                else:
                    try:
                        claim = self.store.faults.renew(claim_token)
                    except ClaimError as exc:
                        raise Conflict(
                            f"claim token not valid for fault {fault_id}: {exc}"
                        ) from None
                    if claim.fault_id != fault_id:
                        raise Conflict(f"that claim token holds fault {claim.fault_id}")
        elif fault_id is not None or claim_token is not None:
            raise Invalid("fault_id and claim_token belong to AV sessions (mode 'av')")
        try:
            snapshot = self.scene_snapshot(scene_id) if scene_id is not None else None
            env = self.make_env(snapshot)
            session = Session(
                session_id=uuid.uuid4().hex[:12],
                mode=mode,
                operator=operator,
                input_device=input_device,
                env=env,
                store=self.store,
                scene_id=scene_id,
                scene_snapshot=snapshot,
                fault_id=fault_id,
                claim_token=claim_token,
                seed=seed,
                rate_hz=self.config.rate_hz,
                on_review=self.on_review,
                handoff=self.handoff,
            )
        except BaseException:
            if claimed_here and claim_token is not None:
                with contextlib.suppress(ClaimError):
                    self.store.faults.release(claim_token)
            raise
        return session

    def get_session(self, session_id: str) -> Session:
        session = self.sessions.get(session_id)
        if session is None:
            raise NotFound(f"no session {session_id!r} (it was closed, or the server restarted)")
        return session

    def close_session(self, session_id: str) -> None:
        """End one session; `NotFound` when there is none of that id (closed already)."""
        with self._lock:
            session = self.sessions.pop(session_id, None)
        if session is None:
            raise NotFound(f"no session {session_id!r}")
        self.tabs.forget(session_id)
        self._end_session(session)

    def _end_session(self, session: Session) -> None:
        if self.viser is not None:
            self.viser.session_closed(session)
        session.close()

    def counts(self) -> dict[str, int]:
        return {
            "demos": self.store.count(EpisodeFilter()) - self.store.count(mode="rollout"),
            "faults_open": len(self.store.faults.list("open")),
            "faults_claimed": len(self.store.faults.list("claimed")),
        }

    def close(self) -> None:
        self.tabs.stop()
        with self._lock:  # every session still open, taken at once: none is missed or twice
            sessions = list(self.sessions.values())
            self.sessions.clear()
        for session in sessions:
            self._end_session(session)
        if self.viser is not None:
            self.viser.stop()
            self.viser = None
        if self._inference is not None:
            self._inference.close()
            self._inference = None
        if self.handoff is not None:
            with contextlib.suppress(Exception):
                self.handoff.close()
            self.handoff = None
        if self.training is not None:
            self.training.close()
            self.training = None
        self.jobs.close()
        if self.publisher is not None:
            self.publisher.close()
            self.publisher = None
        self.store.close()
