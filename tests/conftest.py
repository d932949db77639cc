import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

import introspect  # noqa: E402,F401  (registers the env)
from introspect.env.runner import EpisodeRunner, make_env  # noqa: E402


@pytest.fixture(scope="session")
def env():
    return make_env()


@pytest.fixture()
def runner(env):
    return EpisodeRunner(env, 0.0)
