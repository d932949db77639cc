"""Fetch pick-and-place with a wrist that turns about the world z axis.

Gymnasium-Robotics' ``FetchPickAndPlace`` (official ``mujoco`` bindings) with
three changes (SPEC §2): a 5-D action ``[dx, dy, dz, gripper, dyaw]``, a block
whose initial yaw is drawn in ``[-yaw_range, yaw_range]``, and a 26th
observation entry, the block's yaw relative to the gripper's, wrapped to
(-pi/4, pi/4] because a cube looks the same every quarter turn.

The observation is computed from cached MuJoCo ids, once per step: the parent
class looks every name up again on every call, which costs as much as a good
part of the physics.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces

# gymnasium_robotics prints a notice about Adroit envs on import; keep
# our stdout clean (``--json`` output is parsed by other tools).
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv
    from gymnasium_robotics.utils import rotations

OBS_DIM = 26  # 25 Fetch entries + relative yaw
GOAL_DIM = 3
NET_INPUT_DIM = OBS_DIM + GOAL_DIM  # what the networks see: observation ⊕ desired goal
MAX_DYAW = 0.1  # rad per step at |dyaw| = 1
MAX_GRIP_YAW = math.pi / 2  # the commanded wrist yaw stays within this
QUARTER = math.pi / 2

# The gripper's rest orientation in Fetch: quaternion (1, 0, 1, 0) normalised.
_BASE_QUAT = np.array([1.0, 0.0, 1.0, 0.0]) / math.sqrt(2.0)
_BASE_MAT_T = rotations.quat2mat(_BASE_QUAT).T


def wrap_quarter(angle: float) -> float:
    """Wrap an angle to (-pi/4, pi/4]: a cube's yaw is defined modulo pi/2."""
    return math.pi / 4 - ((math.pi / 4 - angle) % QUARTER)


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about the world z axis."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


_EPS4 = np.finfo(np.float64).eps * 4.0


def _mat2euler(m: np.ndarray) -> tuple[float, float, float]:
    """``rotations.mat2euler`` for one matrix with scalar maths (same formulas, no array temporaries)."""
    # numpy's arctan2, not math.atan2: the two differ in the last bit, and results are pinned.
    atan2 = np.arctan2
    cy = np.sqrt(m[2, 2] * m[2, 2] + m[1, 2] * m[1, 2])
    if cy > _EPS4:
        return (-atan2(m[1, 2], m[2, 2]), -atan2(-m[0, 2], cy), -atan2(m[0, 1], m[0, 0]))
    return (0.0, -atan2(-m[0, 2], cy), -atan2(-m[1, 0], m[1, 1]))


class FetchPickAndPlaceRotEnv(MujocoFetchPickAndPlaceEnv):
    """``introspect/FetchPickAndPlaceRot-v0``: pick-and-place with wrist yaw.

    Action ``[dx, dy, dz, gripper, dyaw]`` in [-1, 1]; ``dyaw`` turns the
    commanded wrist yaw by at most ``MAX_DYAW`` rad per step. Observation: the
    Fetch dict with a 26-D ``observation``.
    """

    # "human" needs a display; headless machines (CI, clusters) offer offscreen modes only.
    metadata = {
        **MujocoFetchPickAndPlaceEnv.metadata,
        "render_modes": (["human"] if os.environ.get("DISPLAY") else []) + ["rgb_array", "depth_array"],
    }

    def __init__(self, block_yaw_range: float = 0.3, reward_type: str = "sparse", **kwargs: Any):
        self.block_yaw_range = float(block_yaw_range)
        self._grip_yaw_cmd = 0.0
        self._ids_ready = False
        super().__init__(reward_type=reward_type, **kwargs)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype="float32")
        obs = self._get_obs()
        self.observation_space = spaces.Dict(
            dict(
                desired_goal=spaces.Box(-np.inf, np.inf, shape=obs["achieved_goal"].shape, dtype="float64"),
                achieved_goal=spaces.Box(-np.inf, np.inf, shape=obs["achieved_goal"].shape, dtype="float64"),
                observation=spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype="float64"),
            )
        )

    # ------------------------------------------------------------------ ids
    def _cache_ids(self) -> None:
        m = self.model
        site = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n)  # noqa: E731
        body = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
        joint = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
        self._grip_site = site("robot0:grip")
        self._obj_site = site("object0")
        self._grip_body = body("robot0:gripper_link")
        self._obj_qadr = int(m.jnt_qposadr[joint("object0:joint")])
        fingers = [joint("robot0:r_gripper_finger_joint"), joint("robot0:l_gripper_finger_joint")]
        self._finger_qadr = np.array([m.jnt_qposadr[j] for j in fingers])
        self._finger_dadr = np.array([m.jnt_dofadr[j] for j in fingers])
        # Position actuators take a target relative to the current finger position.
        self._act_qadr_list = [int(m.jnt_qposadr[m.actuator_trnid[i, 0]]) for i in range(m.nu)]
        self._weld_body = None
        for eq_type, o1, o2 in zip(m.eq_type, m.eq_obj1id, m.eq_obj2id):
            if eq_type == mujoco.mjtEq.mjEQ_WELD:
                mocap = m.body_mocapid[o1]
                self._weld_body = o2 if mocap != -1 else o1
                break
        self._dt = self.n_substeps * m.opt.timestep
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._ids_ready = True

    # --------------------------------------------------------------- action
    def _set_action(self, action: np.ndarray) -> None:
        # Position as in Fetch (mocap moved relative to the welded body); the
        # orientation is the rest orientation turned by the commanded yaw.
        pos_delta = action[:3] * 0.05
        gripper = float(action[3])
        yaw = min(max(self._grip_yaw_cmd + MAX_DYAW * float(action[4]), -MAX_GRIP_YAW), MAX_GRIP_YAW)
        self._grip_yaw_cmd = yaw
        d = self.data
        qpos, ctrl = d.qpos, d.ctrl
        for i, adr in enumerate(self._act_qadr_list):
            ctrl[i] = qpos[adr] + gripper
        d.mocap_pos[0] = d.xpos[self._weld_body] + pos_delta
        # yaw_quat(yaw) ⊗ _BASE_QUAT written out: the rest orientation has zero x and z
        # parts, so this is exactly what mju_mulQuat computes, without the temporaries.
        c, s = math.cos(yaw / 2) * _BASE_QUAT[0], math.sin(yaw / 2) * _BASE_QUAT[0]
        quat = d.mocap_quat[0]
        quat[0], quat[1], quat[2], quat[3] = c, -s, c, s

    # ------------------------------------------------------------------ obs
    def grip_yaw(self) -> float:
        """The gripper's yaw about world z relative to its rest orientation."""
        r = self.data.xmat[self._grip_body].reshape(3, 3) @ _BASE_MAT_T
        return math.atan2(r[1, 0], r[0, 0])

    def block_yaw(self) -> float:
        r = self.data.site_xmat[self._obj_site].reshape(3, 3)
        return math.atan2(r[1, 0], r[0, 0])

    def _get_obs(self) -> dict[str, np.ndarray]:
        if not self._ids_ready:
            self._cache_ids()
        m, d, dt = self.model, self.data, self._dt
        grip_pos = d.site_xpos[self._grip_site].copy()
        obj_pos = d.site_xpos[self._obj_site].copy()
        obj_mat = d.site_xmat[self._obj_site].reshape(3, 3)
        obj_rot = _mat2euler(obj_mat)
        # Velocities exactly as Fetch computes them (site Jacobian times qvel, with the
        # kinematics of the last forward pass), not mj_objectVelocity: that reads cvel,
        # one substep older, and differs from Fetch's entries by a few percent.
        jacp, jacr, qvel = self._jacp, self._jacr, d.qvel
        mujoco.mj_jacSite(m, d, jacp, None, self._grip_site)
        grip_velp = (jacp @ qvel) * dt
        mujoco.mj_jacSite(m, d, jacp, jacr, self._obj_site)
        obj_velp = (jacp @ qvel) * dt - grip_velp
        obj_velr = (jacr @ qvel) * dt
        rel_yaw = wrap_quarter(math.atan2(obj_mat[1, 0], obj_mat[0, 0]) - self.grip_yaw())
        obs = np.concatenate(
            [
                grip_pos,
                obj_pos,
                obj_pos - grip_pos,
                d.qpos[self._finger_qadr],
                obj_rot,
                obj_velp,
                obj_velr,
                grip_velp,
                d.qvel[self._finger_dadr] * dt,
                (rel_yaw,),
            ]
        )
        return {"observation": obs, "achieved_goal": obj_pos.copy(), "desired_goal": self.goal.copy()}

    # ----------------------------------------------------------------- step
    def fast_step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """What ``step`` does, without its checks, reward, success test and info dict: the
        runner's hot path (it asks :meth:`is_success` once, after the last step).

        The same calls as gymnasium-robotics' ``step``, so both give identical states.
        """
        action = np.minimum(np.maximum(action, -1.0), 1.0)  # np.clip, without its Python layers
        self._set_action(action)
        self._mujoco_step(action)
        self._step_callback()
        if self.render_mode == "human":
            self.render()
        return self._get_obs()

    def is_success(self) -> bool:
        """The env's success test (block within 5 cm of the goal) on the current state."""
        return bool(self._is_success(self.data.site_xpos[self._obj_site].copy(), self.goal))

    # ---------------------------------------------------------------- reset
    def _reset_sim(self) -> bool:
        ok = super()._reset_sim()
        self._grip_yaw_cmd = 0.0
        yaw = self.np_random.uniform(-self.block_yaw_range, self.block_yaw_range)
        self.data.qpos[self._obj_qadr + 3 : self._obj_qadr + 7] = yaw_quat(yaw)
        mujoco.mj_forward(self.model, self.data)
        return ok

    def _env_setup(self, initial_qpos: dict) -> None:
        super()._env_setup(initial_qpos)
        self._cache_ids()
