"""The viser tab's training panel and policy-preview ghost.

`TrainingPanel(view)` adds a "Training & policy" folder to a tab's GUI: the newest training job
(id, method, status, a progress bar with step of total, mean reward, success estimate, ETA),
kept live from the studio's job records (`server.core.jobs.JobStore.add_listener`), the active
policy, a "Train REF" button (with the number of steps) and a "Policy preview" checkbox.

The preview is a translucent gripper (``/scene/ghost``) at the pose the active policy's action
would move the TCP to from the current state (`server.core.preview`): recomputed after every env
step, reset and policy change, off the control thread, hidden when there is no policy.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from typing import Any

from server.core import geometry
from server.core.errors import StudioError
from server.core.preview import PolicyPreview
from server.core.session_events import SessionEvent
from server.viser.scene import draw_gripper

log = logging.getLogger("avstudio.viser")
GHOST_COLOUR = (90, 150, 255)
DEFAULT_STEPS = 200_000


def job_markdown(job: dict[str, Any] | None) -> str:
    """The panel's text for one job record (None: no job yet)."""
    if job is None:
        return "no training job yet: press **Train REF** or `POST /api/train`"
    p = job.get("progress") or {}
    step, total = p.get("step") or 0, p.get("total") or job.get("steps")
    lines = [f"job `{job['job_id']}` · {job.get('method') or '?'} · **{job['status']}**"]
    parts = [f"step {step:,}" + (f" / {total:,}" if total else "")]
    if p.get("mean_reward") is not None:
        parts.append(f"reward {p['mean_reward']:+.3f}")
    if p.get("success") is not None:
        parts.append(f"success {100 * p['success']:.0f} %")
    if p.get("eta_s") is not None and job["status"] == "running":
        parts.append(f"ETA {_duration(p['eta_s'])}")
    lines.append(" · ".join(parts))
    if job.get("policy_version"):
        lines.append(f"policy `{job['policy_version']}`")
    if job.get("error"):
        lines.append(f"error: {job['error']}")
    return "  \n".join(lines)


def job_fraction(job: dict[str, Any] | None) -> float:
    if job is None:
        return 0.0
    if job["status"] == "done":
        return 100.0
    p = job.get("progress") or {}
    total = p.get("total") or job.get("steps") or 0
    return float(min(100.0, 100.0 * (p.get("step") or 0) / total)) if total else 0.0


def _duration(seconds: float) -> str:
    s = max(0, round(float(seconds)))
    return f"{s} s" if s < 90 else f"{s // 60} min {s % 60:02d} s"


class TrainingPanel:
    """One tab's training panel and ghost (see the module docstring)."""

    def __init__(self, view) -> None:
        self.view, self.studio = view, view.frontend.studio
        gui, session = view.client.gui, view.session
        newest = self.studio.jobs.list()
        self._job_id = newest[-1]["job_id"] if newest else None
        with gui.add_folder("Training & policy"):
            self._text = gui.add_markdown(job_markdown(newest[-1] if newest else None))
            self._bar = gui.add_progress_bar(job_fraction(newest[-1] if newest else None))
            self._steps = gui.add_number("Steps", DEFAULT_STEPS, min=1000, step=1000)
            self._train = gui.add_button("Train REF", color="violet")
            self._policy = gui.add_markdown(self._policy_text(self.studio.active_policy()))
            self._toggle = gui.add_checkbox("Policy preview", True, hint="ghost TCP of the policy")
        self._train.on_click(lambda _: self._start_training())
        self._toggle.on_update(lambda _: self._on_toggle())
        grip = geometry.gripper_mesh(session.gripper)
        scene = view.client.scene
        self._ghost = scene.add_frame(
            "/scene/ghost", axes_length=0.02, axes_radius=0.001, visible=False
        )
        draw_gripper(scene, grip, "/scene/ghost/gripper", GHOST_COLOUR, opacity=0.35)
        self.preview = PolicyPreview(view.frontend.policy_cache, session.env, self._show_ghost)
        self._removers = [
            self.studio.jobs.add_listener(self._on_job),
            session.add_listener(self._on_session),
        ]
        self.studio.add_policy_listener(self._on_policy)
        self.refresh()

    # -- training -------------------------------------------------------------------------
    def _on_job(self, job: dict[str, Any]) -> None:
        if self._job_id is not None and job["job_id"] != self._job_id:
            current = next(
                (j for j in self.studio.jobs.list() if j["job_id"] == self._job_id), None
            )
            if current is not None and current["status"] not in ("done", "failed", "cancelled"):
                return  # keep showing the job in progress
        self._job_id = job["job_id"]
        self._text.content = job_markdown(job)
        self._bar.value = job_fraction(job)
        self._bar.animated = job["status"] in ("submitting", "queued", "running")

    def _start_training(self) -> None:
        steps = int(self._steps.value)

        def submit() -> None:
            try:
                job = self.studio.submit_training(
                    {"method": "ref", "steps": steps, "source": {"viser": self.view.session.id}}
                )
            except StudioError as exc:
                self.view.notify("Training not started", str(exc), "red")
                return
            self._job_id = job["job_id"]
            self._on_job(job)
            self.view.notify("Training", f"job {job['job_id']} is {job['status']}", "blue")

        threading.Thread(target=submit, daemon=True, name="viser-train").start()

    # -- policy and preview ---------------------------------------------------------------
    def _policy_text(self, version: str | None) -> str:
        return f"active policy: `{version}`" if version else "active policy: none yet"

    def _on_policy(self, version: str | None) -> None:
        self._policy.content = self._policy_text(version)
        if version:
            self.view.notify("New policy", f"{version} is active: the preview follows it", "green")
        self.refresh()

    def _on_toggle(self) -> None:
        self.preview.enabled = bool(self._toggle.value)
        if self.preview.enabled:
            self.refresh()
        else:
            self._ghost.visible = False

    def _on_session(self, event: SessionEvent) -> None:
        if event.kind in ("step", "reset", "recording"):
            self.refresh()

    def refresh(self) -> None:
        """Ask for a preview from the session's current state (cheap; any thread)."""
        session = self.view.session
        obs, state = session.observation_and_replay_state()
        self.preview.request(obs, state[:3], state[3:7])

    def _show_ghost(self, position, wxyz, version) -> None:
        if position is None or not self.preview.enabled:
            self._ghost.visible = False
            return
        self._ghost.position, self._ghost.wxyz = tuple(position), tuple(wxyz)
        self._ghost.visible = True

    def close(self) -> None:
        for remove in self._removers:
            with contextlib.suppress(Exception):
                remove()
        self.studio.remove_policy_listener(self._on_policy)
        self.preview.close()
