import pytest

import introspect  # noqa: F401 -- imported to register the env (it sets MUJOCO_GL before mujoco loads)
from introspect.env.runner import EpisodeRunner, make_env


@pytest.fixture(scope="session")
def env():
    return make_env()


@pytest.fixture()
def runner(env):
    return EpisodeRunner(env, 0.0)
