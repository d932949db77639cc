"""Gymnasium-Robotics 1.4.2 on MuJoCo 3.12 and newer: its joint-type checks, patched.

MuJoCo 3.12 moved to pybind11 3.1, whose enum equality is one-sided: ``np.int32(2) ==
mujoco.mjtJoint.mjJNT_SLIDE`` is True, ``mujoco.mjtJoint.mjJNT_SLIDE == np.int32(2)`` is False, so
``model.jnt_type[i] in (HINGE, SLIDE)`` is False. ``gymnasium_robotics.utils.mujoco_utils`` asserts a
joint's type that way in ``set_joint_qpos``, ``set_joint_qvel``, ``get_joint_qpos`` and
``get_joint_qvel``, and Fetch calls them while it is made, so every Fetch env fails at ``gym.make``.

Upstream fixed it in Farama-Foundation/Gymnasium-Robotics PR #330 ("Fix joint-type comparisons with
MuJoCo 3.12"), merged but in no release yet. Until one is out, :func:`patch_joint_type_checks` swaps
those four module attributes for versions that compare the joint type as a plain ``int``. Fetch looks
them up on the module at each call, so the patch covers ``introspect``'s env and the stock
``FetchPickAndPlace-v4`` alike. It is applied by :mod:`introspect.env.fetch_rot` before the Fetch env
is imported, and only where the installed functions fail (a probe on a one-joint model): on MuJoCo 3.11
and older, or with a fixed release, nothing is replaced. ``tests/test_env_compat.py`` fails once a
release makes the patch unneeded, so that this module is removed then.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from gymnasium_robotics.utils import mujoco_utils

UPSTREAM_FIX = "Farama-Foundation/Gymnasium-Robotics PR #330"
PATCHED = ("set_joint_qpos", "set_joint_qvel", "get_joint_qpos", "get_joint_qvel")

_FREE, _BALL = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
_SCALAR = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
# How many qpos / qvel entries a joint of each type has, as 1.4.2 counts them (its get_joint_qvel
# reads 4 for a ball joint, not 3; kept, so that the patch changes the comparison and nothing else).
_QPOS_DIMS = {_FREE: 7, _BALL: 4}
_QVEL_DIMS = {"set": {_FREE: 6, _BALL: 3}, "get": {_FREE: 6, _BALL: 4}}

_PROBE_XML = '<mujoco><worldbody><body><joint name="s" type="slide"/><geom size="0.1"/></body></worldbody></mujoco>'


def _joint(model: Any, name: str) -> tuple[int, int]:
    """(joint id, joint type as an int) of the joint ``name``."""
    joint_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
    assert joint_id != -1, f"Joint with name '{name}' is not part of the model!"
    joint_type = int(model.jnt_type[joint_id])
    assert joint_type in (_FREE, _BALL, *_SCALAR), f"Joint '{name}' has an unknown type {joint_type}"
    return joint_id, joint_type


def _span(addr: Any, joint_type: int, dims: dict[int, int]) -> slice:
    start = int(addr)
    return slice(start, start + dims.get(joint_type, 1))


def _setter(buffer: str, address: str, dims: dict[int, int]) -> Callable[[Any, Any, str, Any], None]:
    def set_joint(model: Any, data: Any, name: str, value: Any) -> None:
        joint_id, joint_type = _joint(model, name)
        span = _span(getattr(model, address)[joint_id], joint_type, dims)
        value = np.array(value)
        if span.stop - span.start > 1:
            assert value.shape == (span.stop - span.start,), f"Value has incorrect shape {name}: {value}"
        getattr(data, buffer)[span] = value

    return set_joint


def _getter(buffer: str, address: str, dims: dict[int, int]) -> Callable[[Any, Any, str], np.ndarray]:
    def get_joint(model: Any, data: Any, name: str) -> np.ndarray:
        joint_id, joint_type = _joint(model, name)
        return getattr(data, buffer)[_span(getattr(model, address)[joint_id], joint_type, dims)].copy()

    return get_joint


_REPLACEMENTS = {
    "set_joint_qpos": _setter("qpos", "jnt_qposadr", _QPOS_DIMS),
    "set_joint_qvel": _setter("qvel", "jnt_dofadr", _QVEL_DIMS["set"]),
    "get_joint_qpos": _getter("qpos", "jnt_qposadr", _QPOS_DIMS),
    "get_joint_qvel": _getter("qvel", "jnt_dofadr", _QVEL_DIMS["get"]),
}


def joint_type_checks_fail(module: Any = mujoco_utils) -> bool:
    """Whether ``module``'s joint accessors reject a slide joint (the bug the patch mends)."""
    model = mujoco.MjModel.from_xml_string(_PROBE_XML)
    data = mujoco.MjData(model)
    try:
        for name in PATCHED:
            args = (model, data, "s", 0.0) if name.startswith("set") else (model, data, "s")
            getattr(module, name)(*args)
    except AssertionError:
        return True
    return False


def patch_joint_type_checks() -> bool:
    """Replace the four joint accessors where the installed ones fail; True if they were replaced
    (now or by an earlier call). Idempotent."""
    if is_patched():
        return True
    if not joint_type_checks_fail():
        return False
    for name, replacement in _REPLACEMENTS.items():
        setattr(mujoco_utils, name, replacement)
    return True


def is_patched() -> bool:
    """Whether :func:`patch_joint_type_checks` has replaced the accessors in this process."""
    return all(getattr(mujoco_utils, name) is _REPLACEMENTS[name] for name in PATCHED)
