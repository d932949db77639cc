"""Pinned traces of short runs, stored per MuJoCo version in tests/pins/mujoco-<version>/*.npz.

    python scripts/pins.py record [PIN ...]   # make pins-record: recompute every pin and store it
    python scripts/pins.py check  [PIN ...]   # make pins: recompute and compare BIT FOR BIT

``check`` is the same-machine guard for a speed-up: record before, change the hot path,
check after; any changed bit is reported (with the portable verdict alongside).
tests/test_pinned.py is the portable guard that holds on any CPU: it recomputes the same
traces and compares them with :func:`compare`: every discrete array (success, phase
lengths, phases, chosen behaviours, rewards) exactly, every float array within ``ATOL``.

An intended change of behaviour moves the pins: run ``make pins-record`` in the same commit, under
every MuJoCo version that has pins (``make pins-record`` and ``make pins-record-mujoco3``).

MuJoCo's physics moves between releases (3.11 -> 3.12 changes the expert's commands by up to 0.04),
so a pin holds for the MuJoCo version that made it: each version's pins live in their own folder
(:func:`pins_dir`), and ``recorded_on`` names the version too. A MuJoCo without pins is told so
(:func:`missing_pins`), never compared against another version's floats.

Pins (PIN names):
  expert         one episode driven by the scripted expert (seed 11, noise 0.05): obs, command, net input
  heads          the same episode driven by the learned heads in the fixed order
  choreographer  a 6-episode bbrl choreographer run (eval every 3 on 2 episodes, seed 5): train.csv
                 and eval.csv as columns, the CSVs' text and the final weights (the last two: bit check only)
"""

from __future__ import annotations

import csv
import io
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from script_main import Parser, run_main  # scripts/script_main.py, beside this script

os.environ.setdefault("MUJOCO_GL", "egl")

# INTROSPECT_PINS_DIR: record/check a same-machine baseline elsewhere (the committed pins come from one CPU)
PINS_ROOT = Path(os.environ.get("INTROSPECT_PINS_DIR") or Path(__file__).resolve().parents[1] / "tests" / "pins")

# Absolute tolerance of the portable comparison of float arrays (all are O(1): positions in m,
# commands in [-1, 1], state values). Measured on the heads episode: a one-ulp change of every
# head output moves the trace by at most 7.5e-7 (commands; obs 3.5e-8), torch's default vs
# AVX2/AVX-512 kernels by 2.7e-7; a change of one head output by 1e-3 at one step moves it by
# >= 1e-3, a different gripper command by far more. 2e-5 sits between: 25x above the first,
# 50x below the second; it also absorbs a flipped last digit of train.csv's 6 significant digits.
ATOL = 2e-5
RTOL = 0.0

BIT_ONLY = ("text.", "weight.")  # arrays compared only by `check` (bit for bit), not by the portable test
META = ("recorded_on",)  # not compared at all




def _torch_one_thread():
    import torch

    torch.set_num_threads(1)
    return torch


def episode_trace(env, driver, seed: int = 11, noise: float = 0.05) -> dict[str, np.ndarray]:
    """One episode's per-step obs, command and network input, its phases and outcome."""
    from introspect.env.runner import EpisodeRunner
    from introspect.env.seeds import EpisodeSeed

    _torch_one_thread()
    obs, command, net_input, phase = [], [], [], []

    def on_step(rec):
        obs.append(rec.obs.copy())
        command.append(rec.command.copy())
        net_input.append(rec.net_input.copy())
        phase.append(rec.phase)

    res = EpisodeRunner(env, noise).run(driver, EpisodeSeed.derive(seed, 0), on_step=on_step)
    return {
        "obs": np.array(obs), "command": np.array(command), "net_input": np.array(net_input),
        "phase": np.array(phase, dtype=np.int64), "success": np.array(bool(res.success)),
        "completed": np.array(res.completed, dtype=bool), "phase_steps": np.array(res.phase_steps, dtype=np.int64),
    }


def expert_pin(env=None) -> dict[str, np.ndarray]:
    from introspect.env.expert import ExpertDriver
    from introspect.env.runner import make_env

    return episode_trace(env if env is not None else make_env(), ExpertDriver())


def heads_driver():
    from introspect.behaviours.driver import HeadsDriver
    from introspect.behaviours.io import load_behaviours
    from introspect.behaviours.networks import FrozenPolicy

    return HeadsDriver(FrozenPolicy(load_behaviours()))


def heads_pin(env=None) -> dict[str, np.ndarray]:
    from introspect.env.runner import make_env

    return episode_trace(env if env is not None else make_env(), heads_driver())


CHOREOGRAPHER_RUN = dict(variant="bbrl", episodes=6, eval_every=3, eval_episodes=2, seed=5)


def _csv_columns(text: str) -> dict[str, list[str]]:
    rows = list(csv.reader(io.StringIO(text)))
    return {name: [r[i] for r in rows[1:]] for i, name in enumerate(rows[0])}


def choreographer_pin(env=None, out_dir: str | Path | None = None) -> dict[str, np.ndarray]:
    """The run's train.csv/eval.csv as typed columns (values NaN where not computed), plus the
    CSVs' text and the final weights for the bit-exact check."""
    from introspect.behaviours.io import load_behaviours
    from introspect.choreographer.config import ChoreographerConfig
    from introspect.choreographer.records import Provenance
    from introspect.choreographer.train import train_choreographer

    torch = _torch_one_thread()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(out_dir) if out_dir is not None else Path(tmp) / "run"
        train_choreographer(ChoreographerConfig(**CHOREOGRAPHER_RUN), out, load_behaviours(), progress=False,
                            provenance=Provenance())  # its own envs (the lockstep evaluation needs several)
        train_text, eval_text = (out / "train.csv").read_text(), (out / "eval.csv").read_text()
        weights = torch.load(out / "model.pt", weights_only=True)
    train, ev = _csv_columns(train_text), _csv_columns(eval_text)
    value_cols = [c for c in train if c.startswith("value_")]
    pin = {
        "episode": np.array(train["episode"], dtype=np.int64),
        "reward": np.array(train["reward"], dtype=np.float64),  # sums of +-1: any change is >= 1
        "success": np.array(train["success"], dtype=np.int64),
        "behaviours": np.array(train["behaviours"], dtype=str),
        "values": np.array([[float(x) if x else np.nan for x in train[c]] for c in value_cols]).T,
        "eval_episode": np.array(ev["episode"], dtype=np.int64),
        "eval_success": np.array(ev["success"], dtype=np.float64),
        "text.train_csv": np.array(train_text), "text.eval_csv": np.array(eval_text),
    }
    for part, state in weights.items():
        for name, t in state.items():
            pin[f"weight.{part}.{name}"] = t.detach().numpy()
    return pin


PINS: dict[str, Callable[..., dict[str, np.ndarray]]] = {
    "expert": expert_pin, "heads": heads_pin, "choreographer": choreographer_pin,
}


def mujoco_version() -> str:
    """The running MuJoCo's version (the key of its pins)."""
    from importlib.metadata import version

    return version("mujoco")


def pins_dir(mujoco: str | None = None) -> Path:
    """The folder of the pins made under MuJoCo ``mujoco`` (default: the running one)."""
    return PINS_ROOT / f"mujoco-{mujoco or mujoco_version()}"


def pinned_versions() -> list[str]:
    """The MuJoCo versions that have pins, in folder order."""
    return sorted(p.name.removeprefix("mujoco-") for p in PINS_ROOT.glob("mujoco-*") if p.is_dir())


def missing_pins(mujoco: str | None = None) -> str | None:
    """Why the running (or the given) MuJoCo has no pins to compare against, or None if it has them."""
    version = mujoco or mujoco_version()
    if all(pin_path(name, version).exists() for name in PINS):
        return None
    have = ", ".join(pinned_versions()) or "none"
    return (f"no pins recorded under MuJoCo {version} (pinned versions: {have}); "
            f"record them with `make pins-record` in a venv with that MuJoCo")


def pin_path(name: str, mujoco: str | None = None) -> Path:
    return pins_dir(mujoco) / f"{name}.npz"


def load(name: str, mujoco: str | None = None) -> dict[str, np.ndarray]:
    path = pin_path(name, mujoco)
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: {missing_pins(mujoco)}")
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def recorded_mujoco(pin: dict[str, np.ndarray]) -> str:
    """The MuJoCo version a stored pin says it was made under."""
    return str(json.loads(str(pin["recorded_on"])).get("mujoco", "?"))


def save(name: str, pin: dict[str, np.ndarray]) -> Path:
    from introspect.machine import machine_info

    path = pin_path(name)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez(f, recorded_on=np.array(json.dumps(machine_info(), sort_keys=True)), **pin)
    os.replace(tmp, path)
    return path


def _is_float(a: np.ndarray) -> bool:
    return a.dtype.kind in "fc"


def compare(stored: dict[str, np.ndarray], fresh: dict[str, np.ndarray], exact: bool = False,
            atol: float = ATOL, rtol: float = RTOL) -> list[str]:
    """What differs, one line per array ([] = the same).

    Portable (``exact=False``): non-float arrays exactly; float arrays within ``atol + rtol*|stored|``
    (NaN where stored has NaN); arrays named ``text.*``/``weight.*`` skipped.
    ``exact=True``: every array bit for bit (bytes, dtype and shape).
    """
    problems = []
    keys = [k for k in sorted(set(stored) | set(fresh)) if k not in META]
    for k in keys:
        if not exact and k.startswith(BIT_ONLY):
            continue
        if k not in stored or k not in fresh:
            problems.append(f"{k}: only in the {'stored' if k in stored else 'fresh'} pin")
            continue
        a, b = np.asarray(stored[k]), np.asarray(fresh[k])
        if a.shape != b.shape:
            problems.append(f"{k}: shape {b.shape} instead of {a.shape}")
            continue
        if exact:
            if a.dtype != b.dtype or a.tobytes() != b.tobytes():
                problems.append(f"{k}: not bit-identical{_max_diff(a, b)}")
        elif _is_float(a) and _is_float(b):
            nan_a, nan_b = np.isnan(a), np.isnan(b)
            if (nan_a != nan_b).any():
                problems.append(f"{k}: NaN at other places")
                continue
            ok = np.abs(b - a)[~nan_a] <= atol + rtol * np.abs(a)[~nan_a]
            if not ok.all():
                problems.append(f"{k}: {int((~ok).sum())} values beyond the tolerance{_max_diff(a, b)}")
        elif a.dtype.kind != b.dtype.kind or not np.array_equal(a, b):
            problems.append(f"{k}: differs ({_first_diff(a, b)})")
    return problems


def _max_diff(a: np.ndarray, b: np.ndarray) -> str:
    if _is_float(a) and _is_float(b) and a.shape == b.shape:
        d = np.abs(a.astype(np.float64) - b.astype(np.float64))
        d = d[~np.isnan(d)]
        return f" (max abs diff {d.max():.3g})" if d.size else ""
    return ""


def _first_diff(a: np.ndarray, b: np.ndarray) -> str:
    if a.shape != b.shape or a.ndim == 0:
        return f"stored {a!r}, fresh {b!r}"
    i = int(np.argmax((a != b).reshape(-1)))
    return f"first at flat index {i}: stored {a.reshape(-1)[i]!r}, fresh {b.reshape(-1)[i]!r}"


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("action", choices=["record", "check"])
    ap.add_argument("pins", nargs="*", metavar="PIN", help=f"default: all ({', '.join(PINS)})")
    args = ap.parse_args(argv)
    unknown = [n for n in args.pins if n not in PINS]
    if unknown:
        ap.error(f"unknown pin {', '.join(unknown)}; choose from {', '.join(PINS)}")
    import introspect  # noqa: F401  (registers the env)
    from introspect.env.runner import make_env
    from introspect.machine import machine_info

    env = make_env()
    names = args.pins or list(PINS)
    info = machine_info()
    print(f"this machine: {info['cpu']}, torch {info['torch']} ({info['cpu_capability']}), mujoco {info['mujoco']}")
    failed = 0
    for name in names:
        fresh = PINS[name](env)
        if args.action == "record":
            print(f"{name}: recorded {save(name, fresh).resolve()}")
            continue
        if not pin_path(name).exists():
            print(f"{name}: {missing_pins()}")
            failed += 1
            continue
        stored = load(name)
        where = json.loads(str(stored["recorded_on"])) if "recorded_on" in stored else {}
        bits = compare(stored, fresh, exact=True)
        if not bits:
            print(f"{name}: bit-identical")
            continue
        failed += 1
        portable = compare(stored, fresh)
        verdict = "within the portable tolerance" if not portable else "BEYOND the portable tolerance"
        print(f"{name}: NOT bit-identical ({verdict}; recorded on {where.get('cpu', '?')}, "
              f"{where.get('cpu_capability', '?')}, torch {where.get('torch', '?')})")
        for line in portable or bits:
            print(f"  {line}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(run_main(main))
