"""TensorDict keys of play data, beside the task-env keys of ``worlddp.envs.keys`` that it shares.

Per frame t of the state pass: ``row`` (position in the dataset), ``episode``, ``step`` (index within
the episode), ``subtask`` (play
sub-task counter), ``target_task`` (0 cube, 1 button, 2 drawer, 3 window), the ``action`` taken at t and
``retarget`` (the sub-task ended at t); and, with the task-env names, ``ee_pos``, ``ee_yaw``, ``ee_vel``,
``gripper_state``, ``contact`` and ``("privileged", ...)``: ``qpos``, ``qvel``, ``cube_pos`` and, for the
scene, ``button_states``, ``drawer_pos``, ``window_pos``. State keys describe the frame *before* the
action, as OGBench's datasets do. A rendition adds ``pixels`` (3, H, W) uint8 and ``entity_labels``
(H, W) uint8 (entity ids in the task's order).
"""

EPISODE = "episode"
STEP = "step"
SUBTASK = "subtask"
TARGET_TASK = "target_task"
ACTION = "action"
RETARGET = "retarget"
ORACLE_INFO = "oracle_info"  # flat OGBench info the play policy reads; not stored
ENTITY_LABELS = "entity_labels"
ROW = "row"  # the frame's row in the dataset (slot * episode_len + step)
# Added by the samplers' buffers (worlddp.data.dataset.PlayData):
ACTION_CHUNK = "action_chunk"  # dynamics: actions from a frame to the next; policy: the H actions from t
CHUNK_LEN = "chunk_len"  # dynamics: valid length of each action chunk (0 for the last frame)
GOAL_OFFSET = "goal_offset"  # policy: k, the goal frame is t + k
ACTION_IS_PAD = "action_is_pad"  # policy: True for actions after the goal frame (zeroed)
