"""The joint-type patch for gymnasium-robotics 1.4.2 on MuJoCo >= 3.12 (introspect.env.compat)."""

import importlib

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium_robotics.utils import mujoco_utils

import introspect
from introspect.env import compat

MUJOCO = tuple(int(part) for part in mujoco.__version__.split(".")[:2])
ONE_SIDED_ENUMS = MUJOCO >= (3, 12)  # pybind11 3.1: enum == np.int32 is False with the enum on the left


def _stock_module():
    """A fresh copy of gymnasium-robotics' mujoco_utils, as installed (not the patched one)."""
    spec = importlib.util.find_spec(mujoco_utils.__name__)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_bug_is_still_in_the_installed_release_or_the_patch_must_go():
    """Fails the day a gymnasium-robotics release fixes its joint checks (upstream PR #330): then
    delete introspect/env/compat.py and its call in fetch_rot.py, and this test with them."""
    stock = _stock_module()
    assert compat.joint_type_checks_fail(stock) is ONE_SIDED_ENUMS, (
        f"gymnasium-robotics' joint checks {'now pass' if ONE_SIDED_ENUMS else 'fail'} on MuJoCo "
        f"{mujoco.__version__}: the patch for {compat.UPSTREAM_FIX} is no longer needed as written"
    )


def test_patch_is_applied_exactly_where_needed():
    assert compat.is_patched() is ONE_SIDED_ENUMS
    assert compat.joint_type_checks_fail(mujoco_utils) is False  # as the env imported it
    assert compat.patch_joint_type_checks() is ONE_SIDED_ENUMS  # idempotent
    assert compat.is_patched() is ONE_SIDED_ENUMS


def test_patched_accessors_equal_the_stock_ones_where_both_run():
    """The replacements change the comparison and nothing else: same spans, same values, same
    errors, on every joint type of a model (on MuJoCo <= 3.11 the stock functions run too)."""
    xml = """<mujoco><worldbody>
      <body><freejoint name="f"/><geom size="0.1"/></body>
      <body pos="1 0 0"><joint name="b" type="ball"/><geom size="0.1"/></body>
      <body pos="2 0 0"><joint name="h" type="hinge"/><geom size="0.1"/></body>
      <body pos="3 0 0"><joint name="s" type="slide"/><geom size="0.1"/></body>
    </worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    values = {"f": np.arange(1.0, 8.0), "b": np.array([1.0, 0.0, 0.0, 0.0]), "h": 0.25, "s": -0.5}
    vel = {"f": np.arange(6.0), "b": np.array([0.1, 0.2, 0.3]), "h": 0.5, "s": 1.5}
    patched = {name: compat._REPLACEMENTS[name] for name in compat.PATCHED}
    for joint, value in values.items():
        patched["set_joint_qpos"](model, data, joint, value)
        patched["set_joint_qvel"](model, data, joint, vel[joint])
        np.testing.assert_array_equal(patched["get_joint_qpos"](model, data, joint), np.atleast_1d(value))
        got = patched["get_joint_qvel"](model, data, joint)
        np.testing.assert_array_equal(got[: np.size(vel[joint])], np.atleast_1d(vel[joint]))
    with pytest.raises(AssertionError, match="incorrect shape"):
        patched["set_joint_qpos"](model, data, "f", np.zeros(3))
    with pytest.raises(AssertionError, match="not part of the model"):
        patched["get_joint_qpos"](model, data, "nope")
    if not ONE_SIDED_ENUMS:
        stock = _stock_module()
        for joint in values:
            np.testing.assert_array_equal(
                stock.get_joint_qpos(model, data, joint), patched["get_joint_qpos"](model, data, joint)
            )
            np.testing.assert_array_equal(
                stock.get_joint_qvel(model, data, joint), patched["get_joint_qvel"](model, data, joint)
            )


def test_both_our_env_and_stock_fetch_make_reset_and_step():
    for env_id in (introspect.ENV_ID, "FetchPickAndPlace-v4"):
        env = gym.make(env_id)
        obs, _ = env.reset(seed=1)
        for _ in range(3):
            obs, *_ = env.step(env.action_space.sample())
        assert np.isfinite(obs["observation"]).all()
        env.close()
