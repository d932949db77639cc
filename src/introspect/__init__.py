"""introspect: internal states learned from a robot controller's own neuron activations."""

import os

# Headless by default: offscreen rendering through EGL works on CPU-only machines.
os.environ.setdefault("MUJOCO_GL", "egl")

import contextlib  # MUJOCO_GL is set before any import
import io

from introspect.signals import ctrl_c_deferred  # stdlib only: before the heavy imports

with ctrl_c_deferred():
    # Gymnasium loads gymnasium_robotics as a plugin on import, which prints a notice
    # about Adroit envs to stdout; keep stdout clean (``--json`` output is parsed).
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        import gymnasium  # noqa: F401 -- imported for its plugin side effect, with its notice silenced

    from introspect.env import ENV_ID, register_envs  # after gymnasium, with Ctrl-C deferred

    register_envs()

__version__ = "0.1.0"

__all__ = ["ENV_ID", "register_envs", "__version__"]
