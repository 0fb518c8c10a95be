"""``HierarchicalPolicy``: WorldDP as one TorchRL policy (paper Algorithm 1 and "Hierarchical Execution").

At its head an ``ObservationEncoder`` encodes the observation once per step, where a level needs it (and
the goal at an episode's first step). When the current plan's subgoals are used up, the
``SubgoalScheduler`` plans from those states with the configured planner on the latent env towards the
goal slots (for the objects of the current stage) and keeps the best particle's imagined frames as
subgoals. Each subgoal is tracked by the diffusion-policy ``ChunkExecutor`` for ``steps_per_subgoal``
env steps, then the next one; after the last, the next stage is planned from a fresh observation
(cube-triple: one cube per stage; scene-composite: buttons, then drawer and window; the stages cycle, an MPC
loop). With grasp-first (entity-state cube tasks, not in the paper) a stage whose cube the contact head sees
free is planned towards the cube's grasp first (``worlddp.planning.grasp_goal``). All state lives in the
tensordict (``primer()``), so the policy runs under ``env.rollout`` and TorchRL collectors. The subgoal
source is swappable: ``GeneratedSubgoals`` (a diffusion model proposing one subgoal at a time) is HECRL*.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn as nn
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.data import Unbounded
from torchrl.envs import TensorDictPrimer

from worlddp.envs import get_task, keys
from worlddp.modules.diffusion import DiffusionPolicy, policy_context
from worlddp.modules.state_encoders import encoder_keys
from worlddp.planning import (
    INIT_MEANS,
    SUBGOALS,
    SamplingPlanner,
    planning_start,
    select_targets,
)
from worlddp.planning.cost import (
    FIRST_OBJECT_SLOT,
    most_changed_object,
    object_slot_cost,
)
from worlddp.planning.grasp_goal import HELD, GraspGoal, grasp_mask, is_grasp_plan
from worlddp.planning.seeds import KeypointSeeds
from worlddp.policy.executor import ChunkExecutor
from worlddp.policy.flat import flat_reader, synced_clock, write_flat
from worlddp.policy.keys import (
    CHOSEN,
    COUNT,
    GOAL,
    INDEX,
    IS_INIT,
    NEW_SUBGOAL,
    OBSERVED,
    OBSERVED_GOAL,
    PLAN_LENGTH,
    PLAN_RATIO,
    PLAN_SECONDS,
    PLAN_START,
    PLANNED,
    STAGE,
    START_DISTANCE,
    STEP,
    SUBGOAL,
    SUBGOAL_STEPS,
    TARGET,
    TRACKING,
)

DEFAULT_STAGES = {
    "cube-single": ["all"],
    "cube-triple": [0, 1, 2],  # one cube per stage, in this order
    "scene-direct": ["most_changed"],  # the one scored object whose slot differs most from the goal's
    "scene-composite": [[1, 2], [3, 4]],  # buttons first, then drawer and window
}
PLACED_RATIO = 0.1  # skip_placed: an object is placed when its slot is this close to the goal's, relative to
#                     the largest object distance at the episode's start


def scored_objects(task: str) -> list[int]:
    """The objects the task's success criterion looks at (the scene's cube is not scored)."""
    spec = get_task(task)
    return [i for i, name in enumerate(spec.objects) if not (spec.is_scene and name.startswith("cube"))]


def object_distances(slots: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """(..., N, d) -> (..., O): each object slot's mean squared distance to the goal's."""
    return (slots - goal)[..., FIRST_OBJECT_SLOT:, :].pow(2).mean(-1)


def placed_reach(start_distance: torch.Tensor) -> torch.Tensor:
    """(..., O) the episode's start distances -> (..., 1): the distance within which an object counts as placed."""
    return PLACED_RATIO * start_distance.amax(-1, keepdim=True).clamp(min=1e-12)


def placed_objects(slots: torch.Tensor, goal: torch.Tensor, start_distance: torch.Tensor) -> torch.Tensor:
    """(..., N, d) twice and the episode's start distances (..., O) -> (..., O) bool: each object's slot is within
    ``PLACED_RATIO`` of the largest start distance from the goal's."""
    return object_distances(slots, goal) <= placed_reach(start_distance)


def imagined_over_observed(
    imagined: torch.Tensor,
    observed: torch.Tensor,
    goal: torch.Tensor,
    target: torch.Tensor,
    start_distance: torch.Tensor,
) -> torch.Tensor:
    """The plan ratio: (R, N, d) the plan's last imagined frame, the observed slots and the goal, (R, N) the target
    mask, (R, O) the episode's start distances -> (R, 1): the imagined target-slot cost over the observed one, or 0
    (no ratio) where the targets are already placed, since a ratio of two near-zero costs says nothing of the plan."""
    now = object_slot_cost(observed, goal, target)  # (R, 1)
    away = now > placed_reach(start_distance)  # (R, 1)
    ratio = object_slot_cost(imagined, goal, target) / now.clamp(min=1e-12)
    return torch.where(away, ratio, torch.zeros_like(ratio))


def slot_distance(slots: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """(..., N, d) -> (...): mean squared distance over every slot."""
    return (slots - goal).pow(2).mean((-1, -2))


class SubgoalPlan(NamedTuple):
    """A subgoal source's answer for R rows: the subgoals (R, T, N, d), the target masks their cost looked
    at (R, N) and the stages planned for (R,); where rows differ in time scale (``TimeScaledSubgoals``),
    each row's number of subgoals (R,), the later frames repeating its last, and the env steps each of its
    subgoals is tracked (R,). None: all T, and the scheduler's ``steps_per_subgoal``."""

    frames: torch.Tensor
    target: torch.Tensor
    stage: torch.Tensor
    length: torch.Tensor | None = None
    steps: torch.Tensor | None = None


def reached_objects(cost, grasp_goal: GraspGoal, slots: torch.Tensor) -> torch.Tensor:
    """(R, N, d) observed slots -> (R, O) bool: the objects the contact head sees held (where the cost has
    one), or whose reach position the end effector is at (``GraspGoal.at_reach``: buttons and handles)."""
    at_reach = grasp_goal.at_reach(slots)
    return (cost.contact_probs(slots) > HELD) | at_reach if cost.uses_contact else at_reach


class PlannedSubgoals(nn.Module):
    """WorldDP's subgoals: the planner's best imagined frames towards the goal, the cost looking at the
    objects of the current stage (``select_targets``: "all", "most_changed", "image", an index, a list).

    Args:
        planner: a ``SamplingPlanner`` on a ``LatentEnv`` with one frame of history.
        stages: per stage, the cost's target; "most_changed" is the object chosen once per episode.
        seeds: optional keypoint seeds for the particle filter (read ``ee_pos``).
        num_objects: the task's objects (needed for states without object slots: patches).
        skip_placed: stages whose target objects are already placed are skipped (the recipe: cube-triple
            unless ``skip_placed`` says otherwise).
        leave_placed: once the object the contact term asks to touch is placed, it asks for no contact
            at all (not in the paper, whose one-hot reference keeps rewarding contact with an object
            already at its goal, and so plans that push it off again or toggle a button back).
        grasp_goal: grasp-first (not in the paper; ``worlddp.planning.grasp_goal``): where the contact head
            sees the object to touch free, plan towards its grasp instead, the stage left to plan again; the
            plan ends at the first subgoal after which the object is seen held or, for a button or handle,
            the end effector is at its reach position (``ends_plan``). Needs the contact term.
    """

    def __init__(
        self,
        planner: SamplingPlanner,
        stages: list,
        seeds: KeypointSeeds | None = None,
        num_objects: int | None = None,
        skip_placed: bool = False,
        leave_placed: bool = False,
        grasp_goal: GraspGoal | None = None,
    ):
        super().__init__()
        if grasp_goal is not None and not planner.env.cost.uses_contact:
            raise ValueError(
                "grasp-first sees a grasp through the contact head: give a contact run (contact_run=...) with "
                "planner.lambda_plan > 0, or set grasp_first=false"
            )
        if grasp_goal is not None and "image" in stages:
            raise ValueError("grasp-first plans grasps of object slots: it cannot run with the image target")
        if planner.env.observation_spec["slot_history"].shape[0] != 1:
            raise ValueError(
                "the hierarchical policy plans from the current frame only: build the latent env with history=1"
            )
        if not stages:
            raise ValueError("stages must list at least one target")
        self.planner, self.seeds, self.stages, self.num_objects = planner, seeds, list(stages), num_objects
        self.horizon, self.skip_placed, self.leave_placed = planner.planning_horizon, skip_placed, leave_placed
        self.grasp_goal = grasp_goal

    def _target(self, stage: int, chosen: int):
        target = self.stages[stage % len(self.stages)]
        return chosen if target == "most_changed" else target

    def _next_unplaced(self, stage: int, slots, goal, chosen: int, start_distance) -> int:
        """The first stage from ``stage`` on whose target objects are not all placed (``stage`` if all are)."""
        placed = placed_objects(slots, goal, start_distance)  # (O,)
        for offset in range(len(self.stages)):
            target = self._target(stage + offset, chosen)
            indices = range(len(placed)) if target == "all" else [target] if isinstance(target, int) else list(target)
            if not all(bool(placed[i]) for i in indices):
                return stage + offset
        return stage

    def forward(self, slots, goal, stage, ee_pos, ee_vel, chosen, start_distance) -> SubgoalPlan:
        """The plans of R rows at their next stages (R,), with the episode's chosen object (R,) and start
        distances (R, O)."""
        stage = stage.clone()
        if self.skip_placed:
            for i in range(len(slots)):
                stage[i] = self._next_unplaced(int(stage[i]), slots[i], goal[i], int(chosen[i]), start_distance[i])
        targets = [
            select_targets(slots[i], goal[i], self._target(int(stage[i]), int(chosen[i])), self.num_objects)
            for i in range(len(slots))
        ]
        mask, ref = torch.stack([t[0] for t in targets]), torch.stack([t[1] for t in targets])  # (R, N), (R, O)
        if self.leave_placed:
            ref = ref * ~placed_objects(slots, goal, start_distance)  # a placed reference object: no contact wanted
        grasping = self._needs_grasp(slots, ref)  # (R,)
        if grasping.any():
            goal, mask = goal.clone(), mask.clone()
            goal[grasping] = self.grasp_goal(slots[grasping], ref[grasping].argmax(-1))
            mask[grasping] = grasp_mask(mask.shape[-1]).to(mask)
        start = planning_start(slots[:, None], goal, mask, ref)
        if self.seeds is not None:
            start.set(INIT_MEANS, self.seeds(ee_pos, slots))
        subgoals = self.planner(start)[SUBGOALS]
        return SubgoalPlan(subgoals, mask, stage - grasping.long())  # a grasp plan leaves the stage to come

    def _reached(self, slots: torch.Tensor) -> torch.Tensor:
        return reached_objects(self.planner.env.cost, self.grasp_goal, slots)

    def _needs_grasp(self, slots: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
        """(R,) bool: grasp-first rows whose object to touch (``ref``, one-hot), one of those grasped first
        (``GraspGoal.first``), is not reached."""
        if self.grasp_goal is None:
            return torch.zeros(len(slots), dtype=torch.bool, device=slots.device)
        wanted = (ref > 0) & self.grasp_goal.first  # (R, O)
        return wanted.any(-1) & ~(self._reached(slots) & wanted).any(-1)

    def ends_plan(self, slots: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(R,) bool: rows whose grasp plan (``target`` masks (R, N)) is done, an object now reached in
        ``slots`` (R, N, d), so that the goal is planned for from this observation."""
        if self.grasp_goal is None:
            return torch.zeros(len(slots), dtype=torch.bool, device=slots.device)
        return is_grasp_plan(target) & self._reached(slots).any(-1)


class GeneratedSubgoals(nn.Module):
    """HECRL*'s subgoals: one frame of slots sampled by a diffusion model from the current slots, the
    goal slots and the end effector (``worlddp.train.baseline_stages``), towards the whole goal."""

    horizon = 1

    def __init__(self, generator: DiffusionPolicy, inference_steps: int | None = None):
        super().__init__()
        self.generator, self.inference_steps = generator.eval(), inference_steps

    def forward(self, slots, goal, stage, ee_pos, ee_vel, chosen, start_distance) -> SubgoalPlan:
        subgoal = self.generator.sample(policy_context(slots, goal, ee_pos, ee_vel), self.inference_steps)  # (R, N, d)
        return SubgoalPlan(subgoal[:, None], torch.ones(slots.shape[:-1], device=slots.device), stage)


class SubgoalScheduler(TensorDictModuleBase):
    """Asks its subgoal source for new subgoals when they run out and exposes the current one at
    ``("hl", "subgoal")``; each subgoal is tracked for ``steps_per_subgoal`` env steps, or for the steps
    its plan gives (``SubgoalPlan.steps``: ``TimeScaledSubgoals``).

    It reads the states the policy's ``ObservationEncoder`` wrote (``needs_observation`` says where). When
    a subgoal's tracking ends, the observed states' distance to that subgoal is
    written at ``("hl", "tracking")`` beside the distance of the move the subgoal asked for (from the
    plan's start or the previous subgoal). With ``behind_ratio``, tracking that ended farther than
    ``behind_ratio`` x that move from its subgoal makes the policy replan from this observation instead
    of chasing the plan's later subgoals. A source with ``steps_for`` (slots -> (R,) env steps per subgoal)
    also makes it replan where that time scale is no longer the current plan's.

    Args:
        source: ``PlannedSubgoals`` (WorldDP) or ``GeneratedSubgoals`` (HECRL*).
        encoder: observations -> slots (images, or entity features), run by the policy's head.
        steps_per_subgoal: env steps each subgoal is tracked.
        behind_ratio: see above (None: never replan early).
        scored: the objects "most_changed" may choose (default: all).
    """

    def __init__(
        self,
        source: nn.Module,
        encoder: nn.Module,
        steps_per_subgoal: int,
        behind_ratio: float | None = None,
        scored: list[int] | None = None,
    ):
        super().__init__()
        if steps_per_subgoal < 1:
            raise ValueError(f"steps_per_subgoal={steps_per_subgoal} must be >= 1")
        if behind_ratio is not None and not behind_ratio > 0:
            raise ValueError(f"behind_ratio={behind_ratio} must be > 0 (or null: never replan early)")
        self.source, self.encoder = source, encoder.eval()
        self.steps_per_subgoal, self.horizon, self.behind_ratio, self.scored = (
            int(steps_per_subgoal),
            source.horizon,
            behind_ratio,
            scored,
        )
        self.in_keys = [
            OBSERVED,
            OBSERVED_GOAL,
            keys.EE_POS,
            keys.EE_VEL,
            IS_INIT,
            PLANNED,
            PLAN_START,
            INDEX,
            COUNT,
            PLAN_LENGTH,
            SUBGOAL_STEPS,
            STAGE,
            GOAL,
            CHOSEN,
            START_DISTANCE,
            TARGET,
        ]
        self.out_keys = [
            PLANNED,
            PLAN_START,
            SUBGOAL,
            INDEX,
            COUNT,
            PLAN_LENGTH,
            SUBGOAL_STEPS,
            STAGE,
            GOAL,
            CHOSEN,
            START_DISTANCE,
            TARGET,
            PLAN_SECONDS,
            TRACKING,
            PLAN_RATIO,
            NEW_SUBGOAL,
        ]

    @staticmethod
    def needs_observation(flat) -> torch.Tensor:
        """(B,) bool: where this step observes: a new episode, or a subgoal's tracking just ended."""
        return flat(IS_INIT).squeeze(-1) | (flat(COUNT).squeeze(-1) == 0)

    def specs(self) -> dict:
        n, d = self.encoder.slot_shape
        long = dict(dtype=torch.int64)
        return {
            PLANNED: Unbounded((self.horizon, n, d)),
            PLAN_START: Unbounded((n, d)),
            SUBGOAL: Unbounded((n, d)),
            GOAL: Unbounded((n, d)),
            INDEX: Unbounded((1,), **long),
            COUNT: Unbounded((1,), **long),
            PLAN_LENGTH: Unbounded((1,), **long),
            SUBGOAL_STEPS: Unbounded((1,), **long),
            STAGE: Unbounded((1,), **long),
            CHOSEN: Unbounded((1,), **long),
            START_DISTANCE: Unbounded((n - FIRST_OBJECT_SLOT,)),
            PLAN_SECONDS: Unbounded((1,)),
            TARGET: Unbounded((n,)),
            TRACKING: Unbounded((2,)),
            PLAN_RATIO: Unbounded((1,)),
        }

    @staticmethod
    def _tracking(slots, planned, plan_start, done) -> torch.Tensor:
        """(R, 2): the observed slots' distance to subgoal ``done`` (R,) of their plans (R, T, N, d), and the
        distance of the move it asked for (from the plan's start, or the subgoal before it)."""
        rows = torch.arange(len(done), device=done.device)
        reached = planned[rows, done]
        before = torch.where((done == 0)[:, None, None], plan_start, planned[rows, (done - 1).clamp(min=0)])
        return torch.stack([slot_distance(slots, reached), slot_distance(before, reached)], dim=-1)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        flat = flat_reader(tensordict)
        init = flat(IS_INIT).squeeze(-1)
        planned, plan_start, goal, target = (
            flat(PLANNED).clone(),
            flat(PLAN_START).clone(),
            flat(GOAL).clone(),
            flat(TARGET).clone(),
        )
        index, count, stage, chosen = (
            flat(INDEX).clone(),
            flat(COUNT).clone(),
            flat(STAGE).clone(),
            flat(CHOSEN).clone(),
        )
        start_distance = flat(START_DISTANCE).clone()
        length, steps = flat(PLAN_LENGTH).clone(), flat(SUBGOAL_STEPS).clone()
        rows_all = torch.arange(len(init), device=goal.device)
        tracking = torch.zeros(len(init), 2, device=goal.device)
        began = synced_clock(goal.device)
        observe = self.needs_observation(flat)
        slots = flat(OBSERVED)  # valid where observe
        if init.any():
            goal[init] = flat(OBSERVED_GOAL)[init]
            chosen[init] = most_changed_object(slots[init], goal[init], self.scored).unsqueeze(-1)
            start_distance[init] = object_distances(slots[init], goal[init])
            index[init], count[init], stage[init], length[init] = self.horizon, 0, 0, self.horizon
        ended = observe & ~init
        if ended.any():
            tracking[ended] = self._tracking(
                slots[ended], planned[ended], plan_start[ended], index[ended].squeeze(-1) - 1
            )
            replan = torch.zeros_like(ended)
            if self.behind_ratio is not None:
                replan |= ended & (tracking[:, 0] > self.behind_ratio * tracking[:, 1])  # behind: from this observation
            ends_plan = getattr(self.source, "ends_plan", None)
            if ends_plan is not None:
                replan[ended] |= ends_plan(slots[ended], target[ended])
            steps_for = getattr(self.source, "steps_for", None)
            if steps_for is not None:
                replan[ended] |= steps_for(slots[ended]) != steps[ended].squeeze(-1)  # another time scale now
            index[replan] = length[replan]
        seconds, plan_ratio = (
            torch.zeros(len(init), 1, device=goal.device),
            torch.zeros(len(init), 1, device=goal.device),
        )
        need = (index >= length).squeeze(-1)
        if need.any():
            rows = need.nonzero().squeeze(-1)
            plan = self.source(
                slots[rows],
                goal[rows],
                stage[rows].squeeze(-1),
                flat(keys.EE_POS)[rows],
                flat(keys.EE_VEL)[rows],
                chosen[rows].squeeze(-1),
                start_distance[rows],
            )
            planned[rows], target[rows] = plan.frames, plan.target
            length[rows] = self.horizon if plan.length is None else plan.length.unsqueeze(-1)
            steps[rows] = self.steps_per_subgoal if plan.steps is None else plan.steps.unsqueeze(-1)
            if hasattr(self.encoder, "project"):  # states the encoder knows to be impossible are put right
                planned[rows] = self.encoder.project(planned[rows])
            seconds[rows] = synced_clock(goal.device) - began
            last = planned[rows, length[rows].squeeze(-1) - 1]  # (R, N, d): each plan's last subgoal
            ratio = imagined_over_observed(last, slots[rows], goal[rows], target[rows], start_distance[rows])
            plan_ratio[rows] = ratio.masked_fill(is_grasp_plan(target[rows])[:, None], 0.0)  # a grasp: no goal ratio
            plan_start[rows], index[rows], count[rows], stage[rows] = slots[rows], 0, 0, plan.stage.unsqueeze(-1) + 1
        current = planned[rows_all, index.squeeze(-1)]  # (B, N, d)
        new_subgoal = (
            count == 0
        )  # (B, 1): tracking of the current subgoal starts now (the executor samples a new chunk)
        count = count + 1
        advance = count >= steps
        index, count = torch.where(advance, index + 1, index), torch.where(advance, torch.zeros_like(count), count)
        write_flat(
            tensordict,
            {
                PLANNED: planned,
                PLAN_START: plan_start,
                SUBGOAL: current,
                INDEX: index,
                COUNT: count,
                PLAN_LENGTH: length,
                SUBGOAL_STEPS: steps,
                STAGE: stage,
                GOAL: goal,
                CHOSEN: chosen,
                START_DISTANCE: start_distance,
                TARGET: target,
                PLAN_SECONDS: seconds,
                TRACKING: tracking,
                PLAN_RATIO: plan_ratio,
                NEW_SUBGOAL: new_subgoal,
            },
        )
        return tensordict


class ObservationEncoder(TensorDictModuleBase):
    """The head of the hierarchical policy: encodes the current observation once per step, in the rows where
    one of ``consumers`` needs it (``needs_observation(flat) -> (B,) bool``), and the goal at an episode's
    first step, in one call; writes ``OBSERVED`` (zeros in the other rows) and ``OBSERVED_GOAL``."""

    def __init__(self, encoder: nn.Module, consumers: list):
        super().__init__()
        self.encoder, self.consumers = encoder.eval(), consumers
        self.observation_key, self.goal_observation_key = encoder_keys(encoder)
        self.in_keys = [self.observation_key, self.goal_observation_key, IS_INIT, COUNT, STEP]
        self.out_keys = [OBSERVED, OBSERVED_GOAL]

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        flat = flat_reader(tensordict)
        init = flat(IS_INIT).squeeze(-1)
        need = init.clone()
        for consumer in self.consumers:
            need |= consumer.needs_observation(flat)
        current, goal = flat(self.observation_key), flat(self.goal_observation_key)
        observed = torch.zeros(len(init), *self.encoder.slot_shape, device=current.device)
        observed_goal = torch.zeros_like(observed)
        if need.any():
            states = self.encoder(torch.cat([current[need], goal[init]]))  # (needed + init, N, d): one call
            observed[need], observed_goal[init] = states[: int(need.sum())], states[int(need.sum()) :]
        write_flat(tensordict, {OBSERVED: observed, OBSERVED_GOAL: observed_goal})
        return tensordict


class HierarchicalPolicy(TensorDictSequential):
    """Observation encoder -> subgoal scheduler (planner) -> diffusion-policy executor tracking the subgoal,
    the two levels reading the states the head encoded once; optionally -> ``hold`` (``GoalHold``: a zero
    action at the goal), which reads them too."""

    def __init__(self, scheduler: SubgoalScheduler, executor: ChunkExecutor, hold: TensorDictModuleBase | None = None):
        if executor.goal_key != SUBGOAL:
            raise ValueError(f"the executor must track the scheduler's subgoal: build it with goal_key={SUBGOAL}")
        if scheduler.encoder is not executor.encoder:
            raise ValueError(
                "the scheduler and the executor must share one state encoder: the policy's head encodes for both"
            )
        executor.read_observed(NEW_SUBGOAL)
        levels = [scheduler, executor] + ([] if hold is None else [hold])
        head = ObservationEncoder(scheduler.encoder, levels)
        super().__init__(head, *levels)
        self.head, self.scheduler, self.executor, self.hold = head, scheduler, executor, hold

    def primer(self) -> TensorDictPrimer:
        """The policy state of both levels and the hold as env specs (zeros at reset), for ``env.append_transform``."""
        specs = dict(self.executor.primer().primers.items(True, True)) | self.scheduler.specs()
        if self.hold is not None:
            specs |= self.hold.specs()
        return TensorDictPrimer(specs, default_value=0.0, expand_specs=True)
