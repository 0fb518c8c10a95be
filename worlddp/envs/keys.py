"""TensorDict keys written by the task envs (the public contract of ``worlddp.envs.make_env``).

Per step, with E entities (robot, background, objects), O = E - 2 objects, H = W = image size:

=====================  =====================  =======  ===========================================
key                    shape                  dtype    meaning
=====================  =====================  =======  ===========================================
pixels                 (3, H, W)              uint8    RGB from ``front_pixels``
goal_pixels            (3, H, W)              uint8    the goal state rendered with the same look
entity_masks           (E, H, W)              bool     simulator segmentation, one channel per entity
contact                (O,)                   bool     gripper touches each object
success                (1,)                   bool     the paper's criterion, at this step
success_ogbench        (1,)                   bool     OGBench's 4 cm criterion, at this step
cubes_placed           (1,)                   int64    cubes within 12 cm (cube tasks; 0 in the scene)
buttons_match          (1,)                   bool     buttons in their goal state (scene; True for cubes)
ee_pos                 (3,)                   float32  end-effector (pinch site) position, metres
ee_yaw                 (1,)                   float32  end-effector yaw, radians
ee_vel                 (3,)                   float32  end-effector linear velocity, m/s
gripper_state          (1,)                   float32  0 fully open .. 1 fully closed
entity_state           (E, 9)                 float32  raw entity features (``worlddp.envs.entities``)
goal_entity_state      (E, 9)                 float32  the goal state's entity features
episode_index          (1,)                   int64    index of the episode in the suite (or reset count)
("privileged", ...)                                    simulator and object state (below)
=====================  =====================  =======  ===========================================

With ``worlddp.envs.wrist.WristCamera`` appended (the grasp correction's env side), S = 32:

======================== ======== ======== ===============================================
("wrist", "request")     (1,)     bool     input: render the wrist view after this step
("wrist", "depth")       (S, S)   float32  wrist depth, metres along the optical axis
("wrist", "labels")      (S, S)   uint8    entity ids (0 robot, 1 background, 2.. objects)
("wrist", "camera_pos")  (3,)     float32  the wrist camera's world position
("wrist", "camera_rot")  (3, 3)   float32  its world rotation (columns: x, y, z axes)
("wrist", "seen")        (1,)     bool     the view was rendered for this observation
======================== ======== ======== ===============================================

An env made with ``render=False`` has no ``pixels``, ``goal_pixels`` or ``entity_masks`` (the entity-state
track needs physics only).

``privileged``: ``qpos`` (nq,), ``qvel`` (nv,) float32; ``cube_pos`` / ``goal_cube_pos`` (num_cubes, 3)
float32; scene tasks also ``button_states`` / ``goal_button_states`` (2,) int64 and ``drawer_pos``,
``goal_drawer_pos``, ``window_pos``, ``goal_window_pos`` (1,) float32.
"""

PIXELS = "pixels"
GOAL_PIXELS = "goal_pixels"
ENTITY_MASKS = "entity_masks"
CONTACT = "contact"
SUCCESS = "success"
SUCCESS_OGBENCH = "success_ogbench"
CUBES_PLACED = "cubes_placed"
BUTTONS_MATCH = "buttons_match"
EE_POS = "ee_pos"
EE_YAW = "ee_yaw"
EE_VEL = "ee_vel"
GRIPPER_STATE = "gripper_state"
ENTITY_STATE = "entity_state"
GOAL_ENTITY_STATE = "goal_entity_state"
EPISODE_INDEX = "episode_index"

WRIST_REQUEST = ("wrist", "request")
WRIST_DEPTH = ("wrist", "depth")
WRIST_LABELS = ("wrist", "labels")
WRIST_CAMERA_POS = ("wrist", "camera_pos")
WRIST_CAMERA_ROT = ("wrist", "camera_rot")
WRIST_SEEN = ("wrist", "seen")

PRIVILEGED = "privileged"
QPOS = (PRIVILEGED, "qpos")
QVEL = (PRIVILEGED, "qvel")
CUBE_POS = (PRIVILEGED, "cube_pos")
GOAL_CUBE_POS = (PRIVILEGED, "goal_cube_pos")
BUTTON_STATES = (PRIVILEGED, "button_states")
GOAL_BUTTON_STATES = (PRIVILEGED, "goal_button_states")
DRAWER_POS = (PRIVILEGED, "drawer_pos")
GOAL_DRAWER_POS = (PRIVILEGED, "goal_drawer_pos")
WINDOW_POS = (PRIVILEGED, "window_pos")
GOAL_WINDOW_POS = (PRIVILEGED, "goal_window_pos")

# Keys the gymnasium layer emits as uint8 (gymnasium has no bool Box) and the TorchRL layer casts to bool.
BOOL_KEYS = (ENTITY_MASKS, CONTACT, SUCCESS, SUCCESS_OGBENCH, BUTTONS_MATCH)
