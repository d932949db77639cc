"""Pinned short runs: a speed-up of the hot path must not change any result, on any CPU.

The traces are stored in tests/pins/*.npz (``make pins-record``; scripts/pins.py). Here they
are compared portably: discrete outcomes (success, phase lengths, phases, chosen behaviours,
rewards) exactly, float traces within ``pins.ATOL`` (2e-5, see scripts/pins.py for the
measurement), so another CPU's last bits pass and a real change of behaviour fails (the last
two tests show both). The bit-for-bit check on one machine is ``make pins``.

Pins hold per MuJoCo version (tests/pins/mujoco-<version>/): the running MuJoCo's own pins are
compared; a MuJoCo without pins skips the float comparison and says so, and the discrete outcomes
that every version must keep (the expert and the heads succeed, in the same phase lengths) are still
checked against every stored version.

If an intended change of behaviour moves a pin, re-record (``make pins-record``) in the same commit.
"""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import introspect.env.runner as runner_module
from introspect.behaviours.driver import HeadsDriver

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
if str(SCRIPTS) not in sys.path:  # pins.py imports its neighbour script_main.py, as when it runs as a script
    sys.path.insert(0, str(SCRIPTS))
_spec = importlib.util.spec_from_file_location("pins", SCRIPTS / "pins.py")
pins = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pins)


def _ulp(a: np.ndarray) -> np.ndarray:
    return np.nextafter(a, np.array(np.inf, dtype=a.dtype))


class _Nudged(HeadsDriver):
    """The learned heads with every command (or the one at step ``at``) passed through ``change``."""

    def __init__(self, change, at=None):
        super().__init__(pins.heads_driver().policy)
        self.change, self.at, self.n = change, at, 0

    def command(self, phase, net_input, obs, goal):
        cmd = super().command(phase, net_input, obs, goal)
        self.n += 1
        return self.change(cmd.copy()) if self.at in (None, self.n) else cmd


def _changed(pin_problems: list[str]) -> set[str]:
    return {p.split(":")[0] for p in pin_problems}


def _own_pin(name: str) -> dict[str, np.ndarray]:
    """The running MuJoCo's stored pin, or a skip that says none was recorded under it."""
    missing = pins.missing_pins()
    if missing is not None:
        pytest.skip(missing)
    return pins.load(name)


DISCRETE = ("success", "completed", "phase_steps", "phase")


@pytest.mark.parametrize("name", ["expert", "heads"])
def test_episode_outcomes_are_those_of_every_pinned_mujoco(env, name):
    """Success and phase lengths do not depend on the MuJoCo version (3.11 and 4.2 both give them)."""
    fresh = pins.PINS[name](env)
    assert bool(fresh["success"])
    for version in pins.pinned_versions():
        stored = pins.load(name, version)
        assert {k: stored[k].tolist() for k in DISCRETE} == {k: fresh[k].tolist() for k in DISCRETE}, version


@pytest.mark.parametrize("name", ["expert", "heads"])
def test_expert_and_heads_episodes_match_their_pins(env, name):
    stored, fresh = _own_pin(name), pins.PINS[name](env)
    assert pins.compare(stored, fresh) == [], name


def test_choreographer_run_matches_its_pin(env):
    stored, fresh = _own_pin("choreographer"), pins.choreographer_pin(env)
    assert len(fresh["episode"]) == pins.CHOREOGRAPHER_RUN["episodes"]
    assert pins.compare(stored, fresh) == []


def test_last_bit_differences_pass(env):
    stored = _own_pin("heads")
    # A one-ulp change of every stored float passes the portable check but not the bit check.
    ulp_copy = {k: _ulp(v) if v.dtype.kind == "f" else v for k, v in stored.items()}
    assert pins.compare(stored, ulp_copy) == []
    assert _changed(pins.compare(stored, ulp_copy, exact=True)) == {"obs", "command", "net_input"}
    # A one-ulp change of the heads' output at every step, carried through the physics for a
    # whole episode: the discrete outcomes stay, the floats move (< 1e-6) within the tolerance.
    for direction in (np.inf, -np.inf):
        fresh = pins.episode_trace(env, _Nudged(lambda c, d=direction: np.nextafter(c, np.float32(d))))
        assert pins.compare(stored, fresh, exact=True) != []
        assert pins.compare(stored, fresh) == []


def test_a_real_behaviour_change_fails(env, monkeypatch):
    stored = _own_pin("heads")
    # In the stored copy: one command component off by 1e-3; one phase a step longer.
    copy = {k: v.copy() for k, v in stored.items()}
    copy["command"][5, 2] += 1e-3
    copy["phase_steps"][1] += 1
    assert _changed(pins.compare(stored, copy)) == {"command", "phase_steps"}
    # Recomputed: one head output off by 1e-3 at one step (the discrete outcomes stay the same).
    def plus(c):
        c[0] += 1e-3
        return c

    fresh = pins.episode_trace(env, _Nudged(plus, at=20))
    assert fresh["phase_steps"].tolist() == stored["phase_steps"].tolist()
    assert {"command", "obs", "net_input"} <= _changed(pins.compare(stored, fresh))
    # Recomputed: a different gripper command while grasping.
    gripper = list(runner_module.GRIPPER)
    gripper[runner_module.GRASP] /= 2
    monkeypatch.setattr(runner_module.DriverBase, "gripper", tuple(gripper))  # every driver's default
    assert "obs" in _changed(pins.compare(stored, pins.heads_pin(env)))
    # The choreographer pin: another chosen behaviour, a value off by 1e-3.
    run = _own_pin("choreographer")
    copy = {k: v.copy() for k, v in run.items()}
    copy["behaviours"][0] = "2" if run["behaviours"][0] != "2" else "0"
    copy["values"][-1, 0] += 1e-3
    assert _changed(pins.compare(run, copy)) == {"behaviours", "values"}


@pytest.mark.parametrize("version", pins.pinned_versions())
@pytest.mark.parametrize("name", list(pins.PINS))
def test_every_pin_is_stored_and_names_its_mujoco(name, version):
    stored = pins.load(name, version)
    assert "recorded_on" in stored and set(stored) - set(pins.META)
    assert pins.recorded_mujoco(stored) == version


def test_both_supported_mujoco_lines_have_pins():
    """The oldest line the package asks for is pinned as well as the newest (pyproject: mujoco>=3.1,<5)."""
    majors = {v.split(".")[0] for v in pins.pinned_versions()}
    assert {"3", "4"} <= majors, pins.pinned_versions()


def test_a_mujoco_without_pins_is_told_so():
    message = pins.missing_pins("0.0.1")
    assert message is not None and "0.0.1" in message and "3.11.0" in message
