"""Twin v3, ``avstudio/BinPicking-v3``: the planner hands over a grasp that holds.

Twin v2's goal is the fill's plan: an approach checked for clearance down to the grasp
segment, not a grasp checked to lift. In 19 of 200 test scenes that goal touches something
inside the grasp window or slips in the lift check while another grasp of the part holds, and
in 16 the drawn target cannot be lifted by any allowed grasp (a neighbour rests on it), so
every controller was capped near 92 % and the demos of a careful operator pointed away from
the observed goal (docs/twin.md, "The scripted demonstrator in v2"). A cell's grasp planner
hands the robot a grasp it expects to hold; v3 models that with the env's own physics.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, ClassVar

import numpy as np

from twin.env_v2 import BinPickingEnvV2
from twin.fill import Fill
from twin.grasping import CollisionProbe, GraspPlan
from twin.held_grasp import HeldGraspChooser
from twin.rotations import quat_to_mat
from twin.start_state import target_candidates

CACHE_SIZE = 4096  # (fill, part) goals kept: a 64-fill pool of 10 parts is 640


class BinPickingEnvV3(BinPickingEnvV2):
    """As :class:`twin.env_v2.BinPickingEnvV2` (spaces, rewards, lift check, sweep), except
    where the goal and the target come from.

    ## Goal grasp
    The goal (obs 18-25, 60-68) is the grasp :class:`twin.held_grasp.HeldGraspChooser` picks
    on the true scene: v2's goal when its whole approach is free and the lift check holds it,
    else the first allowed grasp of the part (5 turns × 5 band positions, depths 7, 9.5, 4.5,
    3 mm) that is free and holds. It is seen through the pose estimate as in v2, and
    :attr:`held_goal` gives it on the true pose (what the scripted demonstrator grasps).

    ## Starting State
    As v2, but the target is drawn among the parts the planner can lift: the parts of largest
    grasp clearance that have a held goal; none of them: the next clearance level, and so on
    (``"any"``: every graspable part with a held goal). A fill where no part has one draws as
    v2 does, and its goal is v2's then. ``{"target": k}`` is taken as given.

    Each (fill, part) goal is planned once per env (≤ 30 lift checks, ≈ 9 ms each) and kept;
    pool fills are met again, fresh fills pay it once per episode.

    ## Version history
    v3: the goal grasp and the target are lift-checked by the planner (above).
    """

    GOAL_RULE: ClassVar[str] = "held"

    def __init__(self, config=None, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__(config, render_mode, **kwargs)
        self._planner = HeldGraspChooser(self, CollisionProbe(self.scene))
        self._goals: OrderedDict[tuple[bytes, int], tuple[np.ndarray, np.ndarray, float, bool]]
        self._goals = OrderedDict()
        self._held_goal: tuple[GraspPlan, float] | None = None

    @property
    def held_goal(self) -> tuple[GraspPlan, float] | None:
        """(grasp on the true grasp segment, depth) of this episode's goal when it holds."""
        return self._held_goal

    @property
    def goal_lift_checks(self) -> int:
        """Lift checks the goal planning has cost this env so far (pool fills: once each)."""
        return self._planner.lift_checks

    def _draw_target(self, rng: np.random.Generator, fill: Fill, requested: Any) -> int:
        if requested is not None:
            return super()._draw_target(rng, fill, requested)
        return int(rng.choice(self._liftable_candidates(fill)))

    def _liftable_candidates(self, fill: Fill) -> np.ndarray:
        """The most accessible parts whose planned goal holds (see the class doc)."""
        fallback = target_candidates(fill, self.config.target_selection)
        if not fill.graspable.any():
            return fallback
        if self.config.target_selection == "any":
            levels = [np.flatnonzero(fill.graspable)]
        else:
            levels = [
                np.flatnonzero(fill.clearance == c)
                for c in sorted(set(fill.clearance[fill.graspable].tolist()), reverse=True)
            ]
        for parts in levels:
            held = [int(p) for p in parts if self._planned(fill, int(p))[3]]
            if held:
                return np.array(held)
        return fallback

    def _goal(self, fill, target: int) -> tuple[np.ndarray, np.ndarray, float]:
        local_p, local_r, depth, held = self._planned(fill, target)
        self._held_goal = None
        if held:
            pos, rot = fill.qpos[target, :3], quat_to_mat(fill.qpos[target, 3:])
            plan = GraspPlan(pos + rot @ local_p, rot @ local_r, float(fill.clearance[target]))
            self._held_goal = (plan, depth)
        return local_p, local_r, depth

    def _planned(self, fill: Fill, target: int) -> tuple[np.ndarray, np.ndarray, float, bool]:
        """(position on the segment and rotation in the part frame, depth, held), kept."""
        # keyed by the fill's content: a restored snapshot may carry any fill under a seed
        key = (fill.qpos.tobytes() + fill.grasp.tobytes() + fill.in_bin.tobytes(), int(target))
        found = self._goals.get(key)
        if found is not None:
            self._goals.move_to_end(key)
            return found
        local_p, local_r, depth = super()._goal(fill, target)
        pos, rot = fill.qpos[target, :3], quat_to_mat(fill.qpos[target, 3:])
        plan = GraspPlan(pos + rot @ local_p, rot @ local_r, float(fill.clearance[target]))
        chosen, chosen_depth = self._planner.choose(plan, depth, plan.rotation, fill, target)
        if self._planner.choice in ("goal", "other"):
            local = (rot.T @ (chosen.position - pos), rot.T @ chosen.rotation)
            found = (*local, float(chosen_depth), True)
        else:  # nothing holds: v2's goal, as a v2 episode has it
            found = (local_p, local_r, depth, False)
        self._goals[key] = found
        if len(self._goals) > CACHE_SIZE:
            self._goals.popitem(last=False)
        return found
