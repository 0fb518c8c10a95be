"""Direct control of one OGBench manipulation scene: state in and out, physics steps without rendering,
RGB and entity-label renders, per-object gripper contact.

OGBench's gym ``reset``/``step`` always render and always sample their own start states; worlddp needs
physics without pixels (state-only play data), exact state replay (render pass, episode suites) and the
stable-worldmodel look. ``Simulator`` drives the OGBench env's own controller and bookkeeping for that
(``set_control``/``pre_step``/``post_step``, the differential-IK arm controller and the scene's button
logic), which is why ``ogbench`` is pinned.
"""

from __future__ import annotations

import os
import threading
import warnings

import mujoco
import numpy as np
import ogbench  # noqa: F401  (registers the OGBench env ids)
from ogbench.manipspace import lie

from worlddp.envs.state import ObjectState, SimState
from worlddp.envs.wrist import WRIST_CAMERA, WRIST_SIZE, add_wrist_camera

LOOKS = ("faithful", "fast")
MIN_IMAGE_SIZE = 16
MAX_IMAGE_SIZE = 1024
SCENE_LIGHT_DIFFUSE = 0.6  # stable-worldmodel's scene light (OGBench default 0.7)
TRANSLATION_PER_UNIT = 0.05  # metres of end-effector motion per unit of an action's dx, dy, dz (OGBench's
#                             action scale: (0.05 m, 0.05 m, 0.05 m, 0.3 rad, 1.0) per step)
_GRIPPER_BODY_PREFIX = "ur5e/robotiq/"
_GEOM_TYPE = int(mujoco.mjtObj.mjOBJ_GEOM)  # a plain int: comparing arrays with the enum is elementwise Python

_GL_HELP = (
    "MuJoCo could not create an OpenGL context for offscreen rendering (MUJOCO_GL={backend!r}): {error}. "
    "worlddp renders headless through EGL by default (it sets MUJOCO_GL=egl when imported before mujoco; "
    "otherwise export MUJOCO_GL=egl yourself). Install the EGL/Mesa libraries "
    "(Debian/Ubuntu: `apt-get install libegl1 libgl1 libgles2 libgl1-mesa-dri`), or pick another backend: "
    "MUJOCO_GL=osmesa (needs `apt-get install libosmesa6`), or MUJOCO_GL=glfw on a machine with a display."
)


class RenderBackendError(RuntimeError):
    """No OpenGL backend could be created for MuJoCo's offscreen renderer."""


def _backend_error(error: BaseException) -> RenderBackendError:
    return RenderBackendError(_GL_HELP.format(backend=os.environ.get("MUJOCO_GL"), error=error))


def _load_ogbench_class(entry_point: str):
    """The OGBench env class; its module imports dm_control, which loads the OpenGL backend named by
    MUJOCO_GL at import time, so a missing GL stack shows up here first."""
    from gymnasium.envs.registration import load_env_creator

    try:
        return load_env_creator(entry_point)
    except (ImportError, OSError, RuntimeError, AttributeError) as error:
        raise _backend_error(error) from error


def make_ogbench_env(ogbench_id: str, image_size: int = 64, mode: str = "task"):
    """The raw OGBench env, uncompiled (cheap): the swm look's opaque arm, no termination at the goal.

    The registered class is instantiated directly: gym.make's env checker resets (and so renders) the env
    before a look could be set."""
    import gymnasium as gym

    registered = gym.spec(ogbench_id)
    kwargs = {
        **registered.kwargs,
        "width": image_size,
        "height": image_size,
        "pixel_transparent_arm": False,
        "terminate_at_goal": False,
        "mode": mode,
    }
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*precision lowered.*")
        return _load_ogbench_class(registered.entry_point)(**kwargs)


def check_image_size(image_size: int, source: str = "image_size") -> int:
    """Validate a square render size and return it as an int."""
    if isinstance(image_size, bool) or not isinstance(image_size, (int, np.integer)):
        raise ValueError(f"{source}={image_size!r} must be an integer number of pixels")
    if not MIN_IMAGE_SIZE <= image_size <= MAX_IMAGE_SIZE:
        raise ValueError(
            f"{source}={image_size} is outside what worlddp renders: {MIN_IMAGE_SIZE}..{MAX_IMAGE_SIZE} pixels "
            "(the paper uses 224, tests use 64)"
        )
    return int(image_size)


def _entity_root(model: mujoco.MjModel, body_id: int) -> str:
    """Name of the child of the world body that contains ``body_id`` ('' for the world itself)."""
    while body_id != 0 and model.body_parentid[body_id] != 0:
        body_id = model.body_parentid[body_id]
    return model.body(body_id).name if body_id != 0 else ""


class Simulator:
    """One OGBench scene with the stable-worldmodel look (opaque arm, camera ``front_pixels``).

    Args:
        ogbench_id: the OGBench visual env id, e.g. ``"visual-cube-single-v0"``.
        entity_bodies: for each entity after robot and background, the name of its top-level body
            (``object_0``, ``buttonbox_0``, ``drawer_base``, ``window``). Everything else that is drawn and
            is not the arm (``ur5e/``) is background.
        image_size: square render size in pixels.
        look: ``"faithful"`` (the model's shadows and 4x multisampling) or ``"fast"`` (no shadows, no
            multisampling: about 4x cheaper on a CPU, a different look; use one look for train and eval).
        light_diffuse: diffuse intensity of the global light, or None to keep OGBench's.
        mode: OGBench's ``"task"`` (worlddp sets start and goal states itself) or ``"data_collection"``
            (play: OGBench randomises the scene at reset and keeps a current sub-task target).
    """

    def __init__(
        self,
        ogbench_id: str,
        entity_bodies: tuple[str, ...],
        image_size: int = 224,
        look: str = "faithful",
        light_diffuse: float | None = None,
        mode: str = "task",
    ):
        if look not in LOOKS:
            raise ValueError(f"look={look!r} is not one of {LOOKS}")
        self.image_size = check_image_size(image_size)
        self.look = look
        self._renderers: dict[int, mujoco.Renderer] = {}  # per thread: a GL context is current in one thread
        self._wrist_renderers: dict[int, mujoco.Renderer] = {}
        self._env = make_ogbench_env(ogbench_id, self.image_size, mode)
        self._compile_without_rendering()
        self._style(light_diffuse)
        self._index_entities(entity_bodies)
        self.is_scene = hasattr(self._env, "_cur_button_states")
        self.num_cubes = int(self._env._num_cubes)
        self.initial_state = self.get_state()

    # ----------------------------------------------------------------------------------------- setup
    def _compile_without_rendering(self) -> None:
        env = self._env
        # worlddp renders through render()/render_labels() only; OGBench's reset would render a goal frame and
        # a first observation. Without that, compiling and play resets need no OpenGL at all.
        env.compute_observation = lambda: None
        env._mjcf_model = env.build_mjcf_model()  # what OGBench's first reset would build, with the wrist camera added
        add_wrist_camera(env._mjcf_model)
        env.reset(seed=0, options=dict(task_id=1))
        self.model: mujoco.MjModel = env._model
        self.data: mujoco.MjData = env._data

    def _style(self, light_diffuse: float | None) -> None:
        if self.look == "fast":
            self.model.vis.quality.shadowsize = 0
            self.model.vis.quality.offsamples = 0
        if light_diffuse is not None:
            self.model.light_diffuse[self.model.light("global").id] = light_diffuse

    def _index_entities(self, entity_bodies: tuple[str, ...]) -> None:
        model = self.model
        roots = [_entity_root(model, int(model.geom_bodyid[g])) for g in range(model.ngeom)]
        # Entity ids: 0 robot, 1 background, 2.. the objects in the task's order.
        geom_entity = np.ones(model.ngeom + 1, dtype=np.uint8)  # last slot: "nothing drawn" -> background
        for g, root in enumerate(roots):
            if root.startswith("ur5e/"):
                geom_entity[g] = 0
            elif root in entity_bodies:
                geom_entity[g] = 2 + entity_bodies.index(root)
        missing = [b for b in entity_bodies if b not in roots]
        if missing:
            raise ValueError(
                f"bodies {missing} not found in the OGBench model; known top-level bodies: {sorted(set(roots))}"
            )
        self._geom_entity = geom_entity
        self._gripper_geom = np.array(
            [model.body(int(model.geom_bodyid[g])).name.startswith(_GRIPPER_BODY_PREFIX) for g in range(model.ngeom)]
        )
        self.num_objects = len(entity_bodies)

    # ------------------------------------------------------------------------------------ state I/O
    def get_state(self) -> SimState:
        buttons = self._env._cur_button_states.copy().astype(np.int64) if self.is_scene else None
        return SimState(self.data.qpos.copy(), self.data.qvel.copy(), buttons)

    def set_state(self, state: SimState) -> None:
        """Put the simulator exactly into ``state`` (controller targets reset, contacts recomputed)."""
        if state.qpos.shape != (self.model.nq,) or state.qvel.shape != (self.model.nv,):
            raise ValueError(
                f"state has qpos {state.qpos.shape} / qvel {state.qvel.shape}, this scene needs "
                f"({self.model.nq},) / ({self.model.nv},)"
            )
        if self.is_scene and (state.button_states is None or len(state.button_states) != 2):
            raise ValueError("a scene state needs button_states with 2 entries")
        mujoco.mj_resetData(self.model, self.data)
        if self.is_scene:
            self._env.set_state(state.qpos, state.qvel, np.asarray(state.button_states, dtype=np.int64))
        else:
            self._env.set_state(state.qpos, state.qvel)
        # OGBench bookkeeping: previous-step info (button edge detection) and derived quantities.
        self._env.pre_step()
        self._env.post_step()

    def play_reset(self, rng: np.random.Generator) -> None:
        """OGBench's own data-collection reset (random arm pose, objects, buttons, drawer and window, and a
        first sub-task target), drawn from ``rng``. Needs ``mode="data_collection"``."""
        self._env.np_random = rng
        self._env.reset()

    def set_new_target(self, p_stack: float) -> None:
        """Pick the next play sub-task target (OGBench's ``set_new_target``; ``p_stack``: cube stacking)."""
        self._env.set_new_target(return_info=False, p_stack=p_stack)

    def ob_info(self) -> dict:
        """OGBench's observation info dict (proprio/*, privileged/*, time, ...), what its oracles read."""
        return self._env.compute_ob_info()

    def object_state(self) -> ObjectState:
        cubes = np.stack([self.data.joint(f"object_joint_{i}").qpos[:3].copy() for i in range(self.num_cubes)])
        if not self.is_scene:
            return ObjectState(cube_pos=cubes)
        return ObjectState(
            cube_pos=cubes,
            button_states=self._env._cur_button_states.copy().astype(np.int64),
            drawer_pos=float(self.data.joint("drawer_slide").qpos[0]),
            window_pos=float(self.data.joint("window_slide").qpos[0]),
        )

    def set_goal(self, goal: ObjectState) -> None:
        """Make ``goal`` the env's target, so that OGBench's own bookkeeping agrees with ours."""
        env = self._env
        for i in range(self.num_cubes):
            env._data.mocap_pos[env._cube_target_mocap_ids[i]] = goal.cube_pos[i]
        if self.is_scene:
            env._target_button_states = np.asarray(goal.button_states, dtype=np.int64).copy()
            env._target_drawer_pos = float(goal.drawer_pos)
            env._target_window_pos = float(goal.window_pos)
            self.model.site("drawer_handle_center_target").pos[1] = goal.drawer_pos
            self.model.site("window_handle_center_target").pos[0] = goal.window_pos
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------------------------- dynamics
    def step(self, action: np.ndarray) -> None:
        """One 20 Hz control step (25 physics substeps) of the normalised 5-D action, no rendering."""
        env = self._env
        env.set_control(np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0))
        env.pre_step()
        mujoco.mj_step(self.model, self.data, nstep=env._n_steps)
        mujoco.mj_rnePostConstraint(self.model, self.data)
        env.post_step()

    def proprio(self) -> dict[str, np.ndarray]:
        """End-effector position (3), yaw (1), linear velocity (3) and gripper state (1): OGBench's
        ``proprio/gripper_opening``, which despite its name is 0 fully open .. 1 fully closed (the
        action's last entry moves it: +1 closes, -1 opens)."""
        env = self._env
        site = env._pinch_site_id
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, site, vel, 0)
        yaw = lie.SO3.from_matrix(self.data.site_xmat[site].reshape(3, 3)).compute_yaw_radians()
        closure = np.clip(self.data.qpos[env._gripper_opening_joint_id] / 0.8, 0.0, 1.0)
        return {
            "ee_pos": self.data.site_xpos[site].astype(np.float32),
            "ee_yaw": np.array([yaw], dtype=np.float32),
            "ee_vel": vel[3:].astype(np.float32),  # world-frame linear velocity (rotational part first)
            "gripper_state": np.array([closure], dtype=np.float32),
        }

    def contacts(self) -> np.ndarray:
        """(num_objects,) bool: the gripper touches each object (contacts of the last physics substep)."""
        out = np.zeros(self.num_objects, dtype=bool)
        ncon = self.data.ncon
        if ncon == 0:
            return out
        g1 = self.data.contact.geom1[:ncon]
        g2 = self.data.contact.geom2[:ncon]
        grip1, grip2 = self._gripper_geom[g1], self._gripper_geom[g2]
        other = np.concatenate([g2[grip1 & ~grip2], g1[grip2 & ~grip1]])
        entities = self._geom_entity[other]
        objects = entities[entities >= 2] - 2
        out[objects] = True
        return out

    # ------------------------------------------------------------------------------------ rendering
    def _renderer_ready(self) -> None:
        """A renderer whose GL context belongs to the calling thread: an EGL / OSMesa context is current in
        one thread only, and some workers (Ray actors) step an env on another thread than made it."""
        thread = threading.get_ident()
        if thread not in self._renderers:
            self._env._renderer = None
            try:
                self._env._initialize_renderer()
            except Exception as error:  # the GL stack fails in many ways (ImportError, RuntimeError, FatalError)
                raise _backend_error(error) from error
            self._renderers[thread] = self._env._renderer  # kept: closing it needs its own thread
        self._env._renderer = self._renderers[thread]

    def render(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB from ``front_pixels``."""
        self._renderer_ready()
        return self._env.render()

    def render_labels(self) -> np.ndarray:
        """(H, W) uint8 entity ids from MuJoCo's segmentation render: 0 robot, 1 background, 2.. objects."""
        self._renderer_ready()
        seg = self._env.render(segmentation=True)  # (H, W, 2): object id, object type
        geom = np.where(seg[..., 1] == _GEOM_TYPE, seg[..., 0], -1)
        return self._geom_entity[geom]  # index -1 is the "nothing drawn" slot

    def _wrist_renderer(self) -> mujoco.Renderer:
        """The wrist camera's renderer of the calling thread (its own image size; see ``_renderer_ready``)."""
        self._renderer_ready()  # the GL context of this thread
        thread = threading.get_ident()
        if thread not in self._wrist_renderers:
            self._wrist_renderers[thread] = mujoco.Renderer(self.model, WRIST_SIZE, WRIST_SIZE)
        return self._wrist_renderers[thread]

    def render_wrist(self) -> tuple[np.ndarray, np.ndarray]:
        """The wrist camera's view (``worlddp.envs.wrist``): (depth (S, S) float32 metres along the optical
        axis, entity ids (S, S) uint8 as ``render_labels``), rendered only when asked for."""
        renderer = self._wrist_renderer()
        renderer.enable_depth_rendering()
        renderer.update_scene(self.data, camera=WRIST_CAMERA)
        depth = renderer.render().astype(np.float32)
        renderer.disable_depth_rendering()
        renderer.enable_segmentation_rendering()
        renderer.update_scene(self.data, camera=WRIST_CAMERA)
        seg = renderer.render()
        renderer.disable_segmentation_rendering()
        geom = np.where(seg[..., 1] == _GEOM_TYPE, seg[..., 0], -1)
        return depth, self._geom_entity[geom]

    def wrist_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The wrist camera's world pose from the forward kinematics: position (3,) and rotation (3, 3), whose
        columns are the camera's x (image right), y (image up) and z (backwards from the view) axes."""
        camera = self.model.camera(WRIST_CAMERA).id
        return self.data.cam_xpos[camera].copy(), self.data.cam_xmat[camera].reshape(3, 3).copy()

    # -------------------------------------------------------------------------------- arrangements
    @property
    def object_sampling_bounds(self) -> np.ndarray:
        """(2, 2) lower/upper xy corners where OGBench places objects in this scene."""
        return np.asarray(self._env._object_sampling_bounds)

    def arrange(
        self,
        rng: np.random.Generator,
        cube_pos: np.ndarray,
        cube_yaw: np.ndarray,
        button_states: np.ndarray | None = None,
        drawer_pos: float | None = None,
        window_pos: float | None = None,
        settle_steps: int = 2,
    ) -> SimState:
        """Build a resting state: objects where given, the arm at a random pose of OGBench's arm-sampling
        box (uniform xyz, random yaw, solved by IK), then a few zero-action steps so that contacts and the
        controller settle (OGBench's own resets do the same)."""
        base = self.initial_state
        buttons = None if button_states is None else np.asarray(button_states, dtype=np.int64)
        self.set_state(SimState(base.qpos.copy(), np.zeros_like(base.qvel), buttons))
        for i in range(self.num_cubes):
            quat = lie.SO3.from_z_radians(float(cube_yaw[i])).wxyz
            self.data.joint(f"object_joint_{i}").qpos[:] = np.concatenate([cube_pos[i], quat])
        if self.is_scene:
            self.data.joint("drawer_slide").qpos[0] = drawer_pos
            self.data.joint("window_slide").qpos[0] = window_pos
        self._env.np_random = rng
        self._env.initialize_arm()  # IK from OGBench's home pose; ends with mj_forward
        self._env.pre_step()
        self._env.post_step()
        for _ in range(settle_steps):
            self.step(np.zeros(5))
        return self.get_state()

    def close(self) -> None:
        wrist = self._wrist_renderers.pop(threading.get_ident(), None)  # a renderer is closed in its own thread
        if wrist is not None:
            wrist.close()
        self._env.close()
