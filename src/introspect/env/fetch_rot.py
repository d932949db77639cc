"""Fetch pick-and-place with a wrist that turns about the world z axis.

Gymnasium-Robotics' ``FetchPickAndPlace`` (official ``mujoco`` bindings) with
three changes (protocol §2): a 5-D action ``[dx, dy, dz, gripper, dyaw]``, a block
whose initial yaw is drawn in ``[-yaw_range, yaw_range]``, and a 26th
observation entry, the block's yaw relative to the gripper's, wrapped to
(-pi/4, pi/4] because a cube looks the same every quarter turn.

Two options give the authors' lineage environment instead (protocol §2, ``EnvOptions``): a goal
fixed for every episode (``goal="fixed"``) and a one-sided block yaw (``block_yaw="one_sided"``).

The observation is computed from cached MuJoCo ids, once per step: the parent
class looks every name up again on every call, which costs as much as a good
part of the physics.
"""

from __future__ import annotations

import contextlib
import functools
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

    from introspect.env.compat import patch_joint_type_checks
    from introspect.env.options import EnvOptions

patch_joint_type_checks()  # MuJoCo >= 3.12 with gymnasium-robotics 1.4.2 (see compat.py)

OBS_DIM = 26  # 25 Fetch entries + relative yaw
GOAL_DIM = 3
NET_INPUT_DIM = OBS_DIM + GOAL_DIM  # what the networks see: observation ⊕ desired goal
MAX_DYAW = 0.1  # rad per step at |dyaw| = 1
MAX_GRIP_YAW = math.pi / 2  # the commanded wrist yaw stays within this
QUARTER = math.pi / 2

# The lineage env (cvas-ug/simple-reactive-nn, robotics/fetch_env.py, reference): the goal is the initial
# gripper position plus this offset, at 0.25 m above the block's rest height; the block's yaw adds
# U(0, ONE_SIDED_QUAT_Z) to the z part of its (1, 0, 0, 0) quaternion, a yaw of 2 atan(u) once normalised.
FIXED_GOAL_OFFSET = np.array([0.05816532, 0.00287504, 0.04996897])
FIXED_GOAL_HEIGHT = 0.25
ONE_SIDED_QUAT_Z = 0.15

# The gripper's rest orientation in Fetch: quaternion (1, 0, 1, 0) normalised.
_BASE_QUAT = np.array([1.0, 0.0, 1.0, 0.0]) / math.sqrt(2.0)
_BASE_W = float(_BASE_QUAT[0])  # its w (= its y) component


def wrap_quarter(angle: float) -> float:
    """Wrap an angle to (-pi/4, pi/4]: a cube's yaw is defined modulo pi/2."""
    return math.pi / 4 - ((math.pi / 4 - angle) % QUARTER)


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` about the world z axis."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


_EPS4 = np.finfo(np.float64).eps * 4.0


def _write_euler(m: list[float], num: np.ndarray, den: np.ndarray, out: np.ndarray) -> None:
    """``rotations.mat2euler`` of one row-major 3x3 matrix ``m`` (9 floats) into ``out`` (3).

    Fetch's formulas and numpy's arctan2 (math.atan2 differs in the last bit, and results
    are pinned), as one call over the three angles; ``num``/``den`` are scratch arrays.
    """
    m00, m01, m02, m10, m11, m12, _, _, m22 = m
    cy = math.sqrt(m22 * m22 + m12 * m12)  # sqrt is correctly rounded: the same bits as np.sqrt
    if cy > _EPS4:
        num[0], num[1], num[2] = m12, -m02, m01
        den[0], den[1], den[2] = m22, cy, m00
    else:
        num[0], num[1], num[2] = 0.0, -m02, -m10
        den[0], den[1], den[2] = 1.0, cy, m11
    np.arctan2(num, den, out=out)
    np.negative(out, out=out)


def _view(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[idx]`` as a view; the indices must be consecutive (they are in Fetch's model)."""
    idx = np.asarray(idx)
    if np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return a[idx[0] : idx[0] + len(idx)]
    raise ValueError(f"indices {idx.tolist()} are not consecutive")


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

    def __init__(self, block_yaw_range: float = 0.3, reward_type: str = "sparse", goal: str = "random",
                 block_yaw: str = "symmetric", **kwargs: Any):
        self.options = EnvOptions(goal, block_yaw)  # ValueError naming an unknown one
        self.block_yaw_range = float(block_yaw_range)
        self._grip_yaw_cmd = 0.0
        self._ids_ready = False
        super().__init__(reward_type=reward_type, **kwargs)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
        obs = self._get_obs()
        self.observation_space = spaces.Dict(
            dict(
                desired_goal=spaces.Box(-np.inf, np.inf, shape=obs["achieved_goal"].shape, dtype=np.float64),
                achieved_goal=spaces.Box(-np.inf, np.inf, shape=obs["achieved_goal"].shape, dtype=np.float64),
                observation=spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64),
            )
        )

    # ------------------------------------------------------------------ ids
    def _cache_ids(self) -> None:
        m = self.model
        site = functools.partial(mujoco.mj_name2id, m, mujoco.mjtObj.mjOBJ_SITE)
        body = functools.partial(mujoco.mj_name2id, m, mujoco.mjtObj.mjOBJ_BODY)
        joint = functools.partial(mujoco.mj_name2id, m, mujoco.mjtObj.mjOBJ_JOINT)
        self._grip_site = site("robot0:grip")
        self._obj_site = site("object0")
        self._grip_body = body("robot0:gripper_link")
        self._obj_qadr = int(m.jnt_qposadr[joint("object0:joint")])
        fingers = [joint("robot0:r_gripper_finger_joint"), joint("robot0:l_gripper_finger_joint")]
        self._finger_qadr = np.array([m.jnt_qposadr[j] for j in fingers])
        self._finger_dadr = np.array([m.jnt_dofadr[j] for j in fingers])
        # Position actuators take a target relative to the current finger position.
        self._act_qadr = np.array([int(m.jnt_qposadr[m.actuator_trnid[i, 0]]) for i in range(m.nu)])
        self._weld_body = None
        for eq_type, o1, o2 in zip(m.eq_type, m.eq_obj1id, m.eq_obj2id):
            if eq_type == mujoco.mjtEq.mjEQ_WELD:
                mocap = m.body_mocapid[o1]
                self._weld_body = o2 if mocap != -1 else o1
                break
        self._dt = self.n_substeps * m.opt.timestep
        # Site Jacobians, one 9 x nv buffer: rows 0-2 the gripper's translation, 3-5 the
        # object's translation, 6-8 its rotation; velocities likewise.
        self._jac = np.zeros((9, m.nv))
        self._vel = np.zeros(9)
        # (Jacobian rows, velocity rows) per site quantity, as views made once.
        self._jac_blocks = tuple((self._jac[r], self._vel[r]) for r in (slice(0, 3), slice(3, 6), slice(6, 9)))
        self._euler_num, self._euler_den = np.zeros(3), np.zeros(3)
        # Views into MjData (its buffers live as long as the env): every `d.site_xpos` access
        # would build a new array object, and the hot path reads a dozen of them per step.
        d = self.data
        self._grip_pos, self._obj_pos = d.site_xpos[self._grip_site], d.site_xpos[self._obj_site]
        self._obj_mat = d.site_xmat[self._obj_site]  # row-major 3x3, flat
        self._grip_mat = d.xmat[self._grip_body]
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self._finger_qpos = _view(d.qpos, self._finger_qadr)
        self._finger_qvel = _view(d.qvel, self._finger_dadr)
        self._weld_pos = d.xpos[self._weld_body]
        self._mocap_pos, self._mocap_quat = d.mocap_pos[0], d.mocap_quat[0]
        self._step_obs = np.empty(OBS_DIM)  # fast_step's observation, overwritten every step
        self._clipped = np.empty(5, dtype=np.float32)  # fast_step's clipped action
        self._ids_ready = True

    # --------------------------------------------------------------- action
    def _set_action(self, action: np.ndarray) -> None:
        # Position as in Fetch (mocap moved relative to the welded body); the
        # orientation is the rest orientation turned by the commanded yaw.
        pos_delta = action[:3] * 0.05
        gripper = float(action[3])
        yaw = min(max(self._grip_yaw_cmd + MAX_DYAW * float(action[4]), -MAX_GRIP_YAW), MAX_GRIP_YAW)
        self._grip_yaw_cmd = yaw
        np.add(self._qpos[self._act_qadr], gripper, out=self._ctrl)
        np.add(self._weld_pos, pos_delta, out=self._mocap_pos)
        # yaw_quat(yaw) ⊗ _BASE_QUAT written out: the rest orientation has zero x and z
        # parts, so this is exactly what mju_mulQuat computes, without the temporaries.
        c, s = math.cos(yaw / 2) * _BASE_W, math.sin(yaw / 2) * _BASE_W
        self._mocap_quat[:] = (c, -s, c, s)

    # ------------------------------------------------------------------ obs
    def grip_yaw(self) -> float:
        """The gripper's yaw about world z relative to its rest orientation."""
        # atan2 of (R @ R_rest^T)[1, 0] and [0, 0]; R_rest^T's first column is exactly
        # (0, 0, 1), so those entries are R[1, 2] and R[0, 2].
        r = self._grip_mat
        return math.atan2(r[5], r[2])

    def block_yaw(self) -> float:
        r = self._obj_mat
        return math.atan2(r[3], r[0])

    def _get_obs(self) -> dict[str, np.ndarray]:
        if not self._ids_ready:
            self._cache_ids()
        obs = self._write_obs(np.empty(OBS_DIM))
        return {"observation": obs, "achieved_goal": obs[3:6].copy(), "desired_goal": self.goal.copy()}

    def _write_obs(self, obs: np.ndarray) -> np.ndarray:
        """Fill ``obs`` (26 floats) with Fetch's 25 entries and the relative yaw; returns ``obs``."""
        m, d, dt = self.model, self.data, self._dt
        grip_pos, obj_pos = self._grip_pos, self._obj_pos
        obs[0:3] = grip_pos
        obs[3:6] = obj_pos
        np.subtract(obj_pos, grip_pos, out=obs[6:9])
        obs[9:11] = self._finger_qpos
        obj_mat = self._obj_mat.tolist()
        _write_euler(obj_mat, self._euler_num, self._euler_den, obs[11:14])
        # Velocities exactly as Fetch computes them (site Jacobian times qvel, with the
        # kinematics of the last forward pass), not mj_objectVelocity: that reads cvel,
        # one substep older, and differs from Fetch's entries by a few percent.
        (grip_jacp, grip_velp), (obj_jacp, obj_velp), (obj_jacr, obj_velr) = self._jac_blocks
        mujoco.mj_jacSite(m, d, grip_jacp, None, self._grip_site)
        mujoco.mj_jacSite(m, d, obj_jacp, obj_jacr, self._obj_site)
        # Three 3-row products, not one 9-row product: BLAS sums a 9-row product's first rows
        # in another order, and results are pinned.
        qvel = self._qvel
        np.matmul(grip_jacp, qvel, out=grip_velp)
        np.matmul(obj_jacp, qvel, out=obj_velp)
        np.matmul(obj_jacr, qvel, out=obj_velr)
        self._vel *= dt
        np.subtract(obj_velp, grip_velp, out=obs[14:17])  # the object's velocity relative to the gripper
        obs[17:20] = obj_velr
        obs[20:23] = grip_velp
        np.multiply(self._finger_qvel, dt, out=obs[23:25])
        obs[25] = wrap_quarter(math.atan2(obj_mat[3], obj_mat[0]) - self.grip_yaw())
        return obs

    # ----------------------------------------------------------------- step
    def fast_step(self, action: np.ndarray) -> np.ndarray:
        """What ``step`` does, without its checks, reward, success test and info dict: the
        runner's hot path (it asks :meth:`is_success` once, after the last step).

        The same calls as gymnasium-robotics' ``step``, so both give identical states.
        Returns the 26-D observation in a buffer the next ``fast_step`` overwrites; the
        desired goal is ``self.goal`` (fixed for the episode).
        """
        # np.clip without its Python layers; into a buffer for the runner's float32 actions
        buf = self._clipped if action.dtype == np.float32 else None
        action = np.minimum(np.maximum(action, -1.0, out=buf), 1.0, out=buf)
        self._set_action(action)
        self._mujoco_step(action)
        self._step_callback()
        if self.render_mode == "human":
            self.render()
        return self._write_obs(self._step_obs)

    def is_success(self) -> bool:
        """The env's success test (block within 5 cm of the goal) on the current state."""
        return bool(self._is_success(self._obj_pos.copy(), self.goal))

    # ---------------------------------------------------------------- reset
    def _reset_sim(self) -> bool:
        ok = super()._reset_sim()
        self._grip_yaw_cmd = 0.0
        if self.options.block_yaw == "one_sided":
            yaw = 2.0 * math.atan(self.np_random.uniform(0.0, ONE_SIDED_QUAT_Z))
        else:
            yaw = self.np_random.uniform(-self.block_yaw_range, self.block_yaw_range)
        self.data.qpos[self._obj_qadr + 3 : self._obj_qadr + 7] = yaw_quat(yaw)
        mujoco.mj_forward(self.model, self.data)
        return ok

    def _sample_goal(self) -> np.ndarray:
        if self.options.goal == "random":
            return super()._sample_goal()
        goal = self.initial_gripper_xpos[:3] + FIXED_GOAL_OFFSET + self.target_offset
        goal[2] = self.height_offset + FIXED_GOAL_HEIGHT
        return goal.copy()

    def _env_setup(self, initial_qpos: dict[str, float | list[float]]) -> None:  # joint name -> qpos
        super()._env_setup(initial_qpos)
        self._cache_ids()
