"""introspect: internal states learned from a robot controller's own neuron activations."""

import os

# Headless by default: offscreen rendering through EGL works on CPU-only machines.
os.environ.setdefault("MUJOCO_GL", "egl")

import contextlib  # noqa: E402
import io  # noqa: E402

# Gymnasium loads gymnasium_robotics as a plugin on import, which prints a notice
# about Adroit envs to stdout; keep stdout clean (``--json`` output is parsed).
try:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        import gymnasium  # noqa: F401
except KeyboardInterrupt:  # Ctrl-C while the heavy imports load (the CLI's handlers are not up yet)
    import sys

    sys.stderr.write("introspect: interrupted\n")
    raise SystemExit(130) from None

from introspect.env import ENV_ID, register_envs  # noqa: E402

__version__ = "0.1.0"

register_envs()

__all__ = ["ENV_ID", "register_envs", "__version__"]
