"""``PlannerPlayPolicy``: a world model's own plans, played in the simulator as play data.

Each episode starts at a frame of play (``PlayFrameStarts``) and heads for the frame ``goal_offset`` steps
later. Every ``T x gap`` steps the planner plans from the current state towards that goal; its candidates
are real play chunks' latents (``planner.real_latents``), so the plan is a sequence of real chunks, and
their raw actions are played open loop. The episodes hold the (state, chunk) pairs the planner's search
picks and what really follows from them: where a search exploits a world model's errors, the data the
world model lacks (data aggregation against model exploitation, as in model-based RL and DAgger).
"""

from __future__ import annotations

import zlib

import torch
import torch.nn as nn
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from worlddp.data import keys as dk
from worlddp.data.entity_states import frame_features, stored_features
from worlddp.data.play_starts import PlayFrameStarts
from worlddp.envs import keys
from worlddp.envs.entities import EntityLayout
from worlddp.planning import INIT_MEANS, PLAN, SamplingPlanner, planning_start, select_targets
from worlddp.planning.prior import LatentPrior
from worlddp.planning.seeds import KeypointSeeds, PlaySeeds


class PlannerPlayPolicy(TensorDictModuleBase):
    """Plays, chunk after chunk, the real play chunks behind the planner's plans.

    Args:
        planner: a ``SamplingPlanner`` whose candidates are snapped to real chunks' latents.
        prior: the ``LatentPrior`` it snaps to; ``library`` (K, gap, 5): the chunks behind its latents.
        encoder: entity features -> the world model's tokens.
        starts: the episodes' starts and goals.
        layout: the task's entity layout.
        seeds: the particle filter's seeds (None: none).
        target: the cost's target objects (``select_targets``).
        num_objects: the task's objects.
    """

    def __init__(
        self,
        planner: SamplingPlanner,
        prior: LatentPrior,
        library: torch.Tensor,
        encoder: nn.Module,
        starts: PlayFrameStarts,
        layout: EntityLayout,
        seeds: KeypointSeeds | PlaySeeds | None = None,
        target="all",
        num_objects: int | None = None,
    ):
        super().__init__()
        if not getattr(planner, "real_latents", False):
            raise ValueError(
                "the planner's plans are played as real chunks: it needs planner.real_latents=true (each candidate "
                "latent replaced by the nearest real play chunk's)"
            )
        if library.shape[0] != prior.latents.shape[0]:
            raise ValueError(f"the library holds {library.shape[0]} chunks, the prior {prior.latents.shape[0]} latents")
        self.planner, self.prior, self.library, self.encoder = planner, prior, library, encoder.eval()
        self.starts, self.layout, self.seeds = starts, layout, seeds
        self.target, self.num_objects = target, num_objects
        self.span = planner.planning_horizon * library.shape[1]  # env steps per plan
        self.in_keys = [dk.EPISODE, dk.STEP, keys.EE_POS, keys.EE_YAW, keys.EE_VEL, keys.GRIPPER_STATE, keys.QPOS]
        if starts.is_scene:
            self.in_keys += [keys.BUTTON_STATES, keys.DRAWER_POS, keys.WINDOW_POS]
        self.out_keys = [dk.ACTION, dk.RETARGET]
        self._plans: dict[int, tuple[int, int, torch.Tensor]] = {}  # batch position -> (episode, step, actions)

    @torch.no_grad()
    def plan(self, frame: TensorDictBase, episode: int, step: int) -> torch.Tensor:
        """The raw actions (span, 5) of the chunks behind the plan from play row ``frame`` of ``episode``."""
        slots = self.encoder(frame_features(self.layout, frame, self.starts.is_scene)[None])  # (1, N, d)
        goal_row = torch.tensor([self.starts.goal_row(episode)])
        goal = self.encoder(stored_features(self.starts.data, self.layout, goal_row))  # (1, N, d)
        mask, reference = select_targets(slots, goal, self.target, self.num_objects)
        start = planning_start(slots[:, None], goal, mask, reference)
        torch.manual_seed(zlib.crc32(f"{episode}/{step}".encode()))  # the same plan whichever worker makes it
        if self.seeds is not None:
            start.set(INIT_MEANS, self.seeds(frame[keys.EE_POS][None], slots))
        plan = self.planner(start)[PLAN][0]  # (T, A), each a real chunk's latent
        chosen = self.prior.nearest(plan)[1]  # (T,)
        return self.library[chosen].reshape(-1, self.library.shape[-1])  # (T * gap, 5)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        flat = tensordict.reshape(-1)
        actions = []
        for position in range(flat.shape[0]):
            frame = flat[position]
            episode, step = int(frame[dk.EPISODE].item()), int(frame[dk.STEP].item())
            began = step - step % self.span
            current = self._plans.get(position)
            if current is None or current[:2] != (episode, began):
                current = (episode, began, self.plan(frame, episode, step))
                self._plans[position] = current
            actions.append(current[2][step - began])
        shape = tensordict.shape
        tensordict.set(dk.ACTION, torch.stack(actions).float().reshape(*shape, -1))
        tensordict.set(dk.RETARGET, torch.zeros(*shape, 1, dtype=torch.bool))
        return tensordict
