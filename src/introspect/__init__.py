"""introspect: internal states learned from a robot controller's own neuron activations."""

import os

# Headless by default: offscreen rendering through EGL works on CPU-only machines.
os.environ.setdefault("MUJOCO_GL", "egl")

from introspect.env import ENV_ID, register_envs  # noqa: E402

__version__ = "0.1.0"

register_envs()

__all__ = ["ENV_ID", "register_envs", "__version__"]
