"""Where a result was made: CPU, torch's CPU kernels, library versions, and this package's own version and
git commit (:func:`software`).

Floating-point results are bit-identical on one machine; on another CPU (or another
``ATEN_CPU_CAPABILITY``) their last bits may differ (docs/reproducibility.md). Runs and
summaries record :func:`machine_info` so a reader knows which numbers to expect to match.
"""

from __future__ import annotations

import os
import platform
import subprocess
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from introspect.records import JSONRecord

NOT_A_CHECKOUT = "not a git checkout"
# Other work on more than this share of the cores (beyond the measuring process itself) makes a rate measured
# now a lower bound, and a projection from it an upper bound.
BUSY_SHARE = 0.5
LOCAL_CHANGES = " with local changes"
_PACKAGE = Path(__file__).resolve().parent  # src/introspect in a checkout


@dataclass(frozen=True)
class Software(JSONRecord):
    """This package's version and the git commit its code came from: the commit's hash (with
    :data:`LOCAL_CHANGES` when tracked files differ from it), or :data:`NOT_A_CHECKOUT` when it runs from
    an installed copy (or git cannot say)."""

    version: str
    commit: str

    def __str__(self) -> str:
        return f"introspect {self.version} ({'commit ' if self.commit != NOT_A_CHECKOUT else ''}{self.commit})"


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _cpuinfo_fields(path: str = "/proc/cpuinfo") -> dict[str, str]:
    """The first value of every field of /proc/cpuinfo (Linux); {} elsewhere."""
    fields: dict[str, str] = {}
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                key, sep, value = line.partition(":")
                if sep:
                    fields.setdefault(key.strip().lower(), value.strip())
    except OSError:
        pass
    return fields


def cpu_model(cpuinfo_path: str = "/proc/cpuinfo") -> str:
    """A human-readable CPU name: x86 'model name'; arm64 Linux has none, so its hardware or
    implementer/part ids; macOS's brand string; else what ``platform`` knows."""
    info = _cpuinfo_fields(cpuinfo_path)
    for key in ("model name", "hardware", "cpu model", "processor name"):
        if info.get(key) and not info[key].isdigit():  # arm's 'processor' field is an index
            return info[key]
    if "cpu implementer" in info:  # arm64 Linux: e.g. implementer 0x41 (Arm), part 0xd0c (Neoverse N1)
        return f"{platform.machine()} (implementer {info['cpu implementer']}, part {info.get('cpu part', '?')})"
    if platform.system() == "Darwin":
        try:
            brand = subprocess.run(["sysctl", "-n", "machdep.cpu.brand_string"], capture_output=True, text=True,
                                   timeout=5).stdout.strip()
            if brand:
                return brand
        except (OSError, subprocess.SubprocessError):
            pass
    return platform.processor() or platform.machine() or "unknown"


def git_commit(package: Path = _PACKAGE) -> str:
    """The commit of the checkout ``package`` (the ``introspect`` folder) is in: only when that folder is
    ``src/introspect`` of a git work tree, never a repository that merely holds an installed copy (a venv
    inside a project)."""
    root = package.parent.parent
    if package.parent.name != "src" or not (root / ".git").exists():
        return NOT_A_CHECKOUT
    try:
        out = subprocess.run(["git", "-C", str(root), "status", "--porcelain=v2", "--branch", "--untracked-files=no"],
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return NOT_A_CHECKOUT
    lines = out.stdout.splitlines()
    oid = next((line.split()[-1] for line in lines if line.startswith("# branch.oid ")), "")
    if out.returncode != 0 or len(oid) < 7 or not all(c in "0123456789abcdef" for c in oid):
        return NOT_A_CHECKOUT  # not a repository git can read, or one with no commit yet
    return oid + (LOCAL_CHANGES if any(not line.startswith("#") for line in lines) else "")


def software() -> Software:
    """This package's version (its installed metadata) and :func:`git_commit`."""
    return Software(version=_version("introspect") or "unknown", commit=git_commit())


@dataclass(frozen=True)
class Load:
    """The 1-minute load average (runnable processes, this one included) against the usable cores."""

    average: float
    cores: int

    @property
    def busy(self) -> bool:
        """Is other work on more than :data:`BUSY_SHARE` of the cores (beyond this process)?"""
        return self.average - 1.0 > BUSY_SHARE * self.cores

    def text(self) -> str:
        return f"load average {self.average:.1f} on {self.cores} core{'s' * (self.cores != 1)}"


def usable_cores() -> int:
    """The cores this process may run on (its affinity), else the machine's."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def current_load() -> Load | None:
    """The machine's load now (None where the system does not report one)."""
    try:
        return Load(average=os.getloadavg()[0], cores=usable_cores())
    except (AttributeError, OSError):
        return None


def machine_info() -> dict[str, str | int | None]:
    """JSON-serialisable facts about this machine and the numeric libraries (torch imported here)."""
    import torch  # lazily: importing this module stays cheap

    try:
        capability = str(torch.backends.cpu.get_cpu_capability())
    except (AttributeError, RuntimeError):  # torch < 2.1 has no get_cpu_capability
        capability = None
    return {
        "cpu": cpu_model(),
        "cpu_capability": capability,  # the kernels torch dispatches to: DEFAULT, AVX2, AVX512, ...
        "aten_cpu_capability": os.environ.get("ATEN_CPU_CAPABILITY") or None,  # a forced capability, if set
        "machine": platform.machine(),
        "system": platform.system(),
        "cores": os.cpu_count(),
        "usable_cores": usable_cores(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "mujoco": _version("mujoco"),
        "numpy": _version("numpy"),
    }


# MUJOCO_GL: what MuJoCo takes as it is imported, and what Gymnasium's offscreen renderer opens.
_GL_OFF = ("disable", "disabled", "off", "false", "0")
_GL_DEFAULT = ("enable", "enabled", "on", "true", "1", "glfw", "")
_GL_PLATFORM = {"Linux": ("egl", "osmesa", "glx"), "Windows": ("wgl",), "Darwin": ("cgl",)}
_GL_RENDER = {"Linux": ("egl", "osmesa", "glfw")}  # what Gymnasium's offscreen renderer opens (elsewhere: glfw)


def mujoco_gl_problem(renders: bool) -> str | None:
    """Why the MUJOCO_GL setting cannot work here, in one line, or None. MuJoCo refuses a value it does not
    know as it is imported, for every command; one that ``renders`` (the ``render`` command) needs a value that
    renders offscreen."""
    value = os.environ.get("MUJOCO_GL")
    if value is None:
        return None
    system = platform.system()
    render = _GL_RENDER.get(system, ("glfw",))
    takes = f"one of {', '.join(render)}, or unset it (then: egl)"
    if value.lower().strip() not in _GL_OFF + _GL_DEFAULT + _GL_PLATFORM.get(system, ()):
        return f"the environment variable MUJOCO_GL is {value!r}, not a value MuJoCo takes: set it to {takes}"
    if renders and value not in render:
        return f"the environment variable MUJOCO_GL is {value!r}, which does not render: set it to {takes}"
    return None


# what each offscreen platform needs on the machine (Linux), named where it is missing
_GL_NEEDS = {"egl": "an EGL driver (Debian/Ubuntu: apt install libegl1)",
             "osmesa": "the OSMesa library (Debian/Ubuntu: apt install libosmesa6)",
             "glfw": "a display (DISPLAY is unset or cannot be opened) and GLFW"}


def renderer_missing(exc: BaseException) -> str:
    """The one line for an offscreen renderer that would not open (``exc``, what it raised): the MUJOCO_GL
    platform, what it needs that this machine lacks, and what to use instead."""
    value = os.environ.get("MUJOCO_GL", "egl")
    need = _GL_NEEDS.get(value, "an OpenGL platform library")
    others = [v for v in _GL_RENDER.get(platform.system(), ("glfw",)) if v != value]
    why = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
    return (f"cannot render with MUJOCO_GL={value}: it needs {need}, which this machine lacks ({why}); install "
            f"it, or set MUJOCO_GL to {' or '.join(others)}")
