"""introspect: internal states learned from a robot controller's own neuron activations."""

import os

# Headless by default: offscreen rendering through EGL works on CPU-only machines.
os.environ.setdefault("MUJOCO_GL", "egl")

import contextlib  # noqa: E402
import io  # noqa: E402

# Gymnasium loads gymnasium_robotics as a plugin on import, which prints a notice
# about Adroit envs to stdout; keep stdout clean (``--json`` output is parsed).
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    import gymnasium  # noqa: F401

from introspect.env import ENV_ID, register_envs  # noqa: E402

__version__ = "0.1.0"

register_envs()

__all__ = ["ENV_ID", "register_envs", "__version__"]
