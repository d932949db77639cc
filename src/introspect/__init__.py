"""introspect: internal states learned from a robot controller's own neuron activations."""

import os

# Headless by default: offscreen rendering through EGL works on CPU-only machines.
os.environ.setdefault("MUJOCO_GL", "egl")

import contextlib  # noqa: E402
import io  # noqa: E402
import signal  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402


@contextlib.contextmanager
def _ctrl_c_deferred():
    """A Ctrl-C while the heavy imports load is held until they end, then exits with one line: raised inside
    a C extension's import, a KeyboardInterrupt can come out as another error (numpy turns it into an
    ImportError), a traceback. Only where Ctrl-C still has Python's default handler, in the main thread."""
    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return
    signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if caught:  # the CLI's handlers are not up yet
        sys.stderr.write("introspect: interrupted\n")
        raise SystemExit(130)


with _ctrl_c_deferred():
    # Gymnasium loads gymnasium_robotics as a plugin on import, which prints a notice
    # about Adroit envs to stdout; keep stdout clean (``--json`` output is parsed).
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        import gymnasium  # noqa: F401

    from introspect.env import ENV_ID, register_envs  # noqa: E402

    register_envs()

__version__ = "0.1.0"

__all__ = ["ENV_ID", "register_envs", "__version__"]
