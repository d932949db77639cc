"""The environment contract (protocol §2)."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import introspect
from introspect.env.fetch_rot import wrap_quarter


def test_check_env_and_spaces():
    env = gym.make(introspect.ENV_ID)
    check_env(env.unwrapped)
    assert env.action_space.shape == (5,)
    assert env.observation_space["observation"].shape == (26,)
    assert env.spec.max_episode_steps == 50
    obs, _ = env.reset(seed=0)
    assert obs["observation"].shape == (26,)


def test_first_25_entries_match_fetch_on_the_step_path(env):
    """Fetch's own observation code run on our env's data, right after steps: bit-identical."""
    from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv

    env.reset(seed=3)
    for k in range(6):
        obs = env.fast_step(np.array([0.3, -0.2, 0.1, 0.5 - 0.2 * k, 1.0], dtype=np.float32))
        fetch = MujocoFetchPickAndPlaceEnv._get_obs(env)["observation"]
        np.testing.assert_array_equal(obs[:25], fetch)


def test_block_yaw_differs_between_seeds(env):
    yaws = []
    for s in range(4):
        env.reset(seed=s)
        yaws.append(env.block_yaw())
    assert len({round(y, 6) for y in yaws}) == 4
    assert all(abs(y) <= 0.3 + 1e-6 for y in yaws)


def test_dyaw_turns_relative_yaw_both_ways(env):
    moves = []
    for sign in (1.0, -1.0):
        obs, _ = env.reset(seed=0)
        start = obs["observation"][25]
        for _ in range(3):
            obs, *_ = env.step(np.array([0, 0, 0, 0, sign], dtype=np.float32))
        moves.append(obs["observation"][25] - start)
    assert abs(moves[0]) > 0.15 and abs(moves[1]) > 0.15
    assert np.sign(moves[0]) == -np.sign(moves[1])


@pytest.mark.parametrize(
    "angle,expected",
    [(0.0, 0.0), (math.pi / 4, math.pi / 4), (-math.pi / 4, math.pi / 4), (0.9, 0.9 - math.pi / 2),
     (-0.9, -0.9 + math.pi / 2)],
)
def test_wrap_quarter(angle, expected):
    assert wrap_quarter(angle) == pytest.approx(expected)
    assert -math.pi / 4 < wrap_quarter(angle) <= math.pi / 4 + 1e-12


def test_rgb_render_headless():
    env = gym.make(introspect.ENV_ID, render_mode="rgb_array", width=64, height=48)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0
