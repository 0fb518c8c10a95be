"""TensorDict keys of the policies' state (declared by their primers, zeros at reset), one place for all.

``dp``: the diffusion-policy executor; ``hl``: the hierarchical policy's high level; ``obs``: the states its
observation encoder wrote this step (read by both levels). The chunk MPC keeps its own ``mpc`` keys
(``worlddp.policy.mpc``).
"""

IS_INIT = "is_init"  # (1,): the first step of an episode (TorchRL's InitTracker)

CHUNK = ("dp", "chunk")  # (H, 5): the chunk being played
STEP = ("dp", "step")  # (1,): actions of it played so far
GOAL_SLOTS = ("dp", "goal_slots")  # (N, d): the goal the chunk was sampled for

PLANNED = ("hl", "subgoals")  # (T, N, d): the imagined frames of the current plan
PLAN_START = ("hl", "plan_start")  # (N, d): the observed slots the current plan started from
SUBGOAL = ("hl", "subgoal")  # (N, d): the one being tracked
INDEX = ("hl", "index")  # (1,): which subgoal; PLAN_LENGTH = none left
COUNT = ("hl", "count")  # (1,): env steps spent on it so far
PLAN_LENGTH = ("hl", "plan_length")  # (1,): the current plan's subgoals (at most T; the later frames repeat its last)
SUBGOAL_STEPS = ("hl", "subgoal_steps")  # (1,): env steps each subgoal of the current plan is tracked
STAGE = ("hl", "stage")  # (1,): the stage of the next plan (taken mod the number of stages)
GOAL = ("hl", "goal_slots")  # (N, d): the final goal, encoded at the first step
CHOSEN = ("hl", "chosen_object")  # (1,): "most_changed" resolved once per episode, from its start and goal frames
START_DISTANCE = ("hl", "start_distance")  # (O,): each object slot's distance to the goal at the episode's start
PLAN_SECONDS = (
    "hl",
    "plan_seconds",
)  # (1,): wall time of the plan made at this step (0: none; the head's encoding apart)
TARGET = ("hl", "target_mask")  # (N,): the slots the last plan's cost looked at
TRACKING = ("hl", "tracking")  # (2,): at the step a subgoal's tracking ended, (observed slots' distance to it,
#                                the distance of the move it asked for); zeros elsewhere
PLAN_RATIO = ("hl", "plan_ratio")  # (1,): at a planning step, the plan's last imagined frame's target-slot cost / the
#                                    observed frame's (below 1: the plan nears the goal in imagination); 0 elsewhere,
#                                    and where the targets were already placed (no distance left to shrink)
HOLDING = ("hl", "holding")  # (1,): the goal hold replaced this step's action (worlddp.policy.hold)
HELD_POS = ("hl", "held_pos")  # (3,): the end-effector position the hold keeps, where the goal was reached
NEW_SUBGOAL = (
    "hl",
    "new_subgoal",
)  # (1,): True at the step a subgoal starts being tracked (the executor samples a new chunk)

OBSERVED = ("obs", "slots")  # (N, d): the current observation's states, where this step needed them (zeros elsewhere)
OBSERVED_GOAL = ("obs", "goal_slots")  # (N, d): the goal observation's states, at an episode's first step
