"""introspect fe-diagnostics: what BBRL reads from a feature network, and the greedy-variability metric."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from introspect.choreographer.diagnostics import FEDiagnostics, FEDiagnosticsConfig, fe_diagnostics, greedy_variability


def test_independent_noise_varies_every_greedy_choice_and_a_constant_input_none():
    rng = np.random.default_rng(0)
    noise = rng.normal(size=(40, 3, 128))
    assert greedy_variability(noise, inits=30, seed=0) == 1.0
    constant = np.broadcast_to(rng.normal(size=(1, 3, 128)), (40, 3, 128))
    assert greedy_variability(constant, inits=30, seed=0) == 0.0
    # between the two: a small per-episode change of a constant input moves only some of the choices
    small = constant + 0.1 * rng.normal(size=(40, 3, 128))
    assert 0.0 < greedy_variability(small, inits=60, seed=0) < 1.0


def test_greedy_variability_is_a_function_of_its_seed_and_refuses_bad_shapes():
    x = np.random.default_rng(1).normal(scale=0.05, size=(10, 3, 16)) + 0.2
    a = greedy_variability(x, inits=40, seed=5)
    assert a == greedy_variability(x, inits=40, seed=5)
    assert (a * 40 * 3) == pytest.approx(round(a * 40 * 3))  # a share of the 120 decisions
    with pytest.raises(ValueError, match="episodes × decision points × features"):
        greedy_variability(x[0], inits=4, seed=0)
    with pytest.raises(ValueError, match="≥ 2 episodes"):
        greedy_variability(x[:1], inits=4, seed=0)
    with pytest.raises(ValueError, match="inits must be positive"):
        greedy_variability(x, inits=0, seed=0)


def test_diagnostics_of_the_shipped_behaviours():
    config = FEDiagnosticsConfig(episodes=4, inits=10, fixed_order_episodes=5, sequence_episodes=1)
    d = fe_diagnostics(None, config)
    assert isinstance(d, FEDiagnostics) and d.behaviours == "shipped"
    assert 0.0 <= d.fixed_order_success <= 1.0
    assert d.states >= 4 * 3 and d.fc2_std_per_dim > 0 and d.fc2_mean_abs >= d.fc2_offset > 0
    assert set(d.contrast) == set(d.contrast_standardised) == {"approach-grasp", "grasp-retract"}
    assert set(d.greedy_variability) == {"raw", "centred", "standardised"}
    assert all(0.0 <= v <= 1.0 for v in d.greedy_variability.values())
    # standardising spreads the inputs, so the choices vary at least as much as on raw fc2
    assert d.greedy_variability["standardised"] >= d.greedy_variability["raw"]
    assert "0-1-2" in d.sequences_succeeding  # the fixed order solves the task
    assert FEDiagnostics.from_json(json.loads(json.dumps(d.to_json()))) == d
    assert fe_diagnostics(None, config) == d  # same seed, same numbers


def test_each_declared_minimum_is_one_the_diagnostics_can_run_at():
    """The smallest values the options accept give numbers, not an internal error (one episode did)."""
    d = fe_diagnostics(None, FEDiagnosticsConfig(episodes=2, inits=1, fixed_order_episodes=0))
    assert d.states >= 2 * 3 and 0.0 <= d.greedy_variability["raw"] <= 1.0


@pytest.mark.parametrize("args, flag", [(["--inits", "0"], "--inits"), (["--episodes", "1"], "--episodes"),
                                        (["--phase-commands", "x"], "--phase-commands")])
def test_cli_refuses_bad_options_with_one_line(args, flag):
    r = subprocess.run([sys.executable, "-m", "introspect.cli", "fe-diagnostics", *args], capture_output=True,
                       text=True)
    assert r.returncode == 2 and flag in r.stderr and len(r.stderr.strip().splitlines()) == 1


def _fe_draws():
    import importlib.util
    from pathlib import Path

    scripts = Path(__file__).resolve().parents[1] / "scripts"
    if str(scripts) not in sys.path:  # the script imports its neighbour script_main.py, as when run
        sys.path.insert(0, str(scripts))
    spec = importlib.util.spec_from_file_location("fe_draws", scripts / "fe_draws.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["fe_draws"] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_the_converged_draw_stops_where_success_is_high_and_the_loss_has_plateaued(tmp_path):
    fe_draws = _fe_draws()
    log = tmp_path / "log.csv"

    def write(loss, success):
        rows = ["stage,episode,loss,success"]
        rows += [f"approach,{i},{x},{s}" for i, (x, s) in enumerate(zip(loss, success))]
        log.write_text("\n".join(rows + ["grasp,0,1.0,1"]) + "\n")

    n = 3000
    falling = [1.0 / (1 + i / 50) for i in range(n)]  # keeps falling by more than 5 % per 250 episodes ...
    flat = [falling[i] if i < 1200 else falling[1200] for i in range(n)]  # ... until episode 1 200
    write(flat, [1] * n)
    # the first multiple of 50 whose last 250 episodes are within 5 % of the 250 before
    assert fe_draws.converged_at(log) == 1550
    write(flat, [0] * 2000 + [1] * 1000)  # success reaches 95 % over the last 100 only at episode 2 095
    assert fe_draws.converged_at(log) == 2100
    write(falling, [1] * n)
    assert fe_draws.converged_at(log) is None
