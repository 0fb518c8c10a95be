"""The object-centric planning cost (paper Section 3.3) and the choice of its target objects.

C(s, c) = MSE(target object slots of s, the goal's) + lambda_plan * CE(c, c_ref), where c is the running
maximum over the imagined trajectory of the contact head's per-object probabilities and c_ref the
one-hot reference of the target object to manipulate. Slots 0 and 1 are the robot and the background; object i
is slot 2 + i. The CE is the per-object binary cross-entropy, averaged over objects: contact with the
target is rewarded and contact with any other object penalised.

Optionally (``lambda_motion`` > 0, not in the paper) each imagined move also pays for the object motion the
contact head does not explain: an object slot's squared move weighted by the probability that nothing
touched the object in the frame the move starts from (``unexplained_motion``). A world model trained on
little play data can imagine a cube grasped and carried within one latent action from a gripper that is
nowhere near it, a subgoal no policy can realise (on the entity-state track the penalty shortens such
carries but lowers WorldDP's success: README, "The entity-state track").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
import torch.nn as nn

FIRST_OBJECT_SLOT = 2  # slot 0: robot, slot 1: background
PROB_EPS = 1e-4  # contact probabilities are clamped to [eps, 1 - eps] inside the log


def object_slot_cost(slots: torch.Tensor, goal: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared distance of the masked slots to the goal's: (..., N, d) -> (..., 1)."""
    per_slot = (slots - goal).pow(2).mean(-1)  # (..., N)
    return ((per_slot * mask).sum(-1) / mask.sum(-1).clamp(min=1)).unsqueeze(-1)


def contact_cross_entropy(contact: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy of contact probabilities (..., O) against the reference (..., O) -> (..., 1)."""
    p = contact.clamp(PROB_EPS, 1 - PROB_EPS)
    return -(reference * p.log() + (1 - reference) * (1 - p).log()).mean(-1, keepdim=True)


def unexplained_motion(before: torch.Tensor, after: torch.Tensor, contact_before: torch.Tensor) -> torch.Tensor:
    """Object motion no contact explains: slots (..., N, d) before and after a move and the contact
    probabilities (..., O) before it -> (..., 1), the mean over objects of each object slot's mean squared
    move times the probability that the object was not in contact when the move began."""
    moved = (after - before)[..., FIRST_OBJECT_SLOT:, :].pow(2).mean(-1)  # (..., O)
    return (moved * (1 - contact_before)).mean(-1, keepdim=True)


class ObjectCentricCost(nn.Module):
    """Terminal cost of an imagined state: ``forward(slots, contact_max, goal, target_mask, contact_ref)``,
    and the optional per-move penalty ``motion_penalty(before, after)``.

    Args:
        contact_head: maps contact inputs to per-object logits (``None``: no contact term, the paper's
            "w/o CP" ablation).
        contact_input: maps slots (..., N, d) to the head's input (e.g. flattened slots).
        lambda_plan: weight of the contact term.
        lambda_motion: weight of the unexplained-motion penalty of each move (0: off, the paper's cost; it
            needs the contact head).
        move_penalty: a further penalty of each move, (before, after) slots -> (..., 1) (e.g.
            ``worlddp.planning.slide_coupling.SlideCoupling``; None: none).
    """

    def __init__(
        self,
        contact_head: nn.Module | None = None,
        contact_input: Callable | None = None,
        lambda_plan: float = 0.1,
        lambda_motion: float = 0.0,
        move_penalty: nn.Module | None = None,
    ):
        super().__init__()
        if contact_head is not None and contact_input is None:
            raise ValueError("a contact head needs its contact_input (slots -> head input)")
        if lambda_motion < 0:
            raise ValueError(f"lambda_motion={lambda_motion} must be >= 0 (0: no unexplained-motion penalty)")
        if lambda_motion > 0 and contact_head is None:
            raise ValueError(
                f"lambda_motion={lambda_motion} weighs object motion by the contact head's probabilities, but there "
                "is no contact head: give a contact run (contact_run=...) or set planner.lambda_motion=0"
            )
        self.contact_head, self.contact_input, self.lambda_plan = contact_head, contact_input, float(lambda_plan)
        self.lambda_motion, self.move_penalty = float(lambda_motion), move_penalty

    @property
    def uses_contact(self) -> bool:
        return self.contact_head is not None and self.lambda_plan != 0.0

    @property
    def uses_motion(self) -> bool:
        return self.lambda_motion > 0.0 or self.move_penalty is not None

    def contact_probs(self, slots: torch.Tensor) -> torch.Tensor:
        """(..., N, d) -> (..., O) contact probabilities of one imagined frame."""
        lead = slots.shape[:-2]
        inputs = self.contact_input(slots.reshape(-1, *slots.shape[-2:]))
        return torch.sigmoid(self.contact_head(inputs)).reshape(*lead, -1)

    def motion_penalty(self, before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
        """``lambda_motion`` x the unexplained motion of one imagined move, plus its ``move_penalty``:
        (..., N, d) twice -> (..., 1)."""
        penalty = torch.zeros(*after.shape[:-2], 1, device=after.device)
        if self.lambda_motion > 0:
            penalty = penalty + self.lambda_motion * unexplained_motion(before, after, self.contact_probs(before))
        if self.move_penalty is not None:
            penalty = penalty + self.move_penalty(before, after)
        return penalty

    def forward(self, slots, contact_max, goal, target_mask, contact_ref) -> torch.Tensor:
        cost = object_slot_cost(slots, goal, target_mask)
        if self.uses_contact:
            cost = cost + self.lambda_plan * contact_cross_entropy(contact_max, contact_ref)
        return cost


TargetChoice = str | int | Sequence[int]  # "all", "most_changed", "image", an object index or a list of them


def most_changed_object(start: torch.Tensor, goal: torch.Tensor, scored: Sequence[int] | None = None) -> torch.Tensor:
    """Index of the object whose slot moves most between start and goal, among the ``scored`` objects
    (default: all): (..., N, d) -> (...,) long."""
    delta = (goal - start)[..., FIRST_OBJECT_SLOT:, :].pow(2).sum(-1)  # (..., O)
    if scored is not None:
        allowed = torch.zeros(delta.shape[-1], dtype=torch.bool, device=delta.device)
        allowed[list(scored)] = True
        delta = delta.masked_fill(~allowed, -1.0)
    return delta.argmax(-1)


def select_targets(
    start: torch.Tensor,
    goal: torch.Tensor,
    target: TargetChoice,
    num_objects: int | None = None,
    scored: Sequence[int] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The cost's ``target_mask`` (..., N) and ``contact_ref`` (..., O) for start/goal states (..., N, d).

    ``target``: ``"all"`` objects, ``"most_changed"`` (the object with the largest slot change among the
    ``scored`` ones, used for scene-direct), an object index, a list of indices (e.g. the two buttons of
    scene-composite), or ``"image"``: every token (robot and background slots too, or every patch of a
    patch state), the paper's image-embedding cost ablation. The contact reference is one-hot, as the
    paper's: the target object farthest from its goal (the one to manipulate next). ``num_objects``
    (default N - 2) sizes it; give it for states whose tokens are not robot, background and objects
    (patches: only ``"image"``).
    """
    lead, n = start.shape[:-2], start.shape[-2]
    object_tokens = num_objects is None or num_objects == n - FIRST_OBJECT_SLOT
    num_objects = n - FIRST_OBJECT_SLOT if num_objects is None else num_objects
    chosen = torch.zeros(*lead, num_objects, device=start.device)
    if target == "image":
        return torch.ones(*lead, n, device=start.device), chosen.fill_(1.0)
    if not object_tokens:
        raise ValueError(
            f"target={target!r} needs object slots, but these states have {n} tokens for {num_objects} objects "
            "(patches?): use target 'image'"
        )
    if target == "all":
        chosen.fill_(1.0)
    elif target == "most_changed":
        chosen.scatter_(-1, most_changed_object(start, goal, scored).unsqueeze(-1), 1.0)
    else:
        indices = [target] if isinstance(target, int) else list(target)
        if isinstance(target, str) or not indices or any(not 0 <= i < num_objects for i in indices):
            raise ValueError(
                f"target={target!r}: use 'all', 'most_changed', 'image' or object indices in 0..{num_objects - 1}"
            )
        chosen[..., indices] = 1.0
    mask = torch.cat([torch.zeros(*lead, FIRST_OBJECT_SLOT, device=start.device), chosen], dim=-1)  # (..., N)
    distance = (goal - start)[..., FIRST_OBJECT_SLOT:, :].pow(2).sum(-1).masked_fill(chosen == 0, -1.0)  # (..., O)
    reference = torch.zeros_like(chosen).scatter_(-1, distance.argmax(-1, keepdim=True), 1.0)
    return mask, reference
