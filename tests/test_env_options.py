"""The environment's two options (protocol §2): the lineage env's fixed goal and one-sided block yaw, recorded
with every artifact and checked where one stage is used on another's environment."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from introspect.behaviours.io import load_behaviours, save_behaviours
from introspect.behaviours.networks import ReactiveNet
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.diagnostics import FEDiagnosticsConfig, fe_diagnostics
from introspect.choreographer.jobs import run_choreographer
from introspect.env.fetch_rot import FIXED_GOAL_HEIGHT, FIXED_GOAL_OFFSET
from introspect.env.options import GYMNASIUM, LINEAGE, EnvOptions
from introspect.env.runner import make_env
from introspect.errors import UsageError
from introspect.experiments.presets import PRESETS


def _resets(options, seeds):
    env = make_env(options)
    out = []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        out.append((env.goal.copy(), env.block_yaw(), obs["observation"].copy()))
    return env, out


def test_fixed_goal_is_the_same_every_episode_25_cm_above_the_table():
    env, resets = _resets(LINEAGE, range(12))
    goals = np.array([g for g, _, _ in resets])
    assert (goals == goals[0]).all()
    expected = env.initial_gripper_xpos[:3] + FIXED_GOAL_OFFSET
    np.testing.assert_allclose(goals[0][:2], expected[:2])
    assert goals[0][2] == pytest.approx(env.height_offset + FIXED_GOAL_HEIGHT)
    blocks = np.array([obs[3:5] for _, _, obs in resets])  # the block's position stays random
    assert len({tuple(np.round(b, 6)) for b in blocks}) == 12


def test_random_goals_differ_between_episodes():
    _, resets = _resets(GYMNASIUM, range(12))
    assert len({tuple(np.round(g, 6)) for g, _, _ in resets}) == 12


def test_one_sided_yaw_lies_in_0_to_0_30_and_is_random():
    _, resets = _resets(EnvOptions("random", "one_sided"), range(60))
    yaws = np.array([y for _, y, _ in resets])
    assert (yaws >= 0).all() and (yaws <= 2 * math.atan(0.15) + 1e-9).all()
    assert yaws.max() > 0.2 and yaws.min() < 0.1 and len(set(np.round(yaws, 6))) == 60
    _, sym = _resets(GYMNASIUM, range(60))
    assert min(y for _, y, _ in sym) < -0.1  # the default still turns both ways


def test_the_default_is_gymnasium_bit_for_bit():
    """make_env() and make_env(GYMNASIUM) are the env the pins were recorded on (tests/test_pinned.py holds
    the trajectories); here: the same resets and steps, bit for bit, and another option changes them."""
    def trace(env):
        out = []
        for s in (0, 5):
            obs, _ = env.reset(seed=s)
            out.append(obs["observation"].copy())
            for _ in range(5):
                out.append(env.fast_step(np.array([0.4, -0.3, 0.2, 0.5, 0.3], dtype=np.float32)).copy())
            out.append(env.goal.copy())
        return np.concatenate(out)

    default = trace(make_env())
    np.testing.assert_array_equal(default, trace(make_env(GYMNASIUM)))
    assert not np.array_equal(default, trace(make_env(EnvOptions("random", "one_sided"))))


def test_an_unknown_option_is_refused():
    with pytest.raises(ValueError, match="unknown goal"):
        EnvOptions("sometimes", "symmetric")
    with pytest.raises(ValueError, match="unknown block yaw"):
        EnvOptions("fixed", "both")


def test_behaviours_carry_their_environment_and_old_files_read_as_gymnasium(tmp_path):
    save_behaviours(ReactiveNet(env=LINEAGE), tmp_path / "lin")
    assert load_behaviours(tmp_path / "lin").env_options() == LINEAGE
    state = ReactiveNet().state_dict()
    del state["env_goal"], state["env_block_yaw"]  # a file from before the options
    torch.save(state, tmp_path / "old.pt")
    assert load_behaviours(tmp_path / "old.pt").env_options() == GYMNASIUM
    state = ReactiveNet().state_dict()
    state["env_goal"] = torch.tensor(7)
    torch.save(state, tmp_path / "bad.pt")
    with pytest.raises(UsageError, match="env_goal must be an int64 index"):
        load_behaviours(tmp_path / "bad.pt")


def test_behaviours_of_another_environment_are_refused_unless_crossing_on_purpose(tmp_path):
    save_behaviours(ReactiveNet(env=LINEAGE), tmp_path / "lin")
    config = ChoreographerConfig(episodes=1, eval_every=1, eval_episodes=1)
    with pytest.raises(UsageError, match=r"made on another environment \(goal fixed, block yaw one_sided\).*"
                                         r"--goal fixed --block-yaw one_sided"):
        run_choreographer(config, tmp_path / "run", tmp_path / "lin")
    assert not (tmp_path / "run").exists()  # refused before anything is written
    crossed = ChoreographerConfig(episodes=1, eval_every=1, eval_episodes=1, cross_env=True)
    result = run_choreographer(crossed, tmp_path / "run", tmp_path / "lin")
    assert result.episodes == 1
    recorded = json.loads((tmp_path / "run" / "config.json").read_text())
    assert (recorded["goal"], recorded["block_yaw"], recorded["cross_env"]) == ("random", "symmetric", True)


def test_cli_refuses_a_mismatch_with_exit_2_and_one_line(tmp_path):
    save_behaviours(ReactiveNet(env=LINEAGE), tmp_path / "lin")
    r = subprocess.run([sys.executable, "-m", "introspect.cli", "evaluate-behaviours", "--behaviours",
                        str(tmp_path / "lin"), "--episodes", "1"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "another environment" in r.stderr


def test_a_preset_on_the_lineage_env_needs_cloned_behaviours():
    with pytest.raises(UsageError, match="needs train_behaviours"):
        PRESETS["quick"].with_overrides(goal="fixed", block_yaw="one_sided", train_behaviours=False)
    smoke = PRESETS["smoke"].with_overrides(goal="fixed", block_yaw="one_sided")
    assert EnvOptions.of(smoke) == LINEAGE


def test_a_run_recorded_before_the_options_is_the_same_run_on_gymnasium(tmp_path):
    """A config.json without goal / block_yaw / cross_env (a run made before they existed) is the same run as
    one in Gymnasium's env: a finished one is skipped as done, not refused as another run."""
    config = ChoreographerConfig(episodes=1, eval_every=1, eval_episodes=1)
    first = run_choreographer(config, tmp_path / "run")
    path = tmp_path / "run" / "config.json"
    recorded = json.loads(path.read_text())
    for key in ("goal", "block_yaw", "cross_env"):
        del recorded[key]
    path.write_text(json.dumps(recorded))
    assert run_choreographer(config, tmp_path / "run") == first
    with pytest.raises(UsageError, match="holds a different run"):
        run_choreographer(ChoreographerConfig(episodes=1, eval_every=1, eval_episodes=1, goal="fixed",
                                              cross_env=True), tmp_path / "run")


def test_fe_diagnostics_reads_behaviours_on_the_env_they_were_cloned_on(tmp_path):
    """Lineage behaviours are diagnosed in the lineage env, the fixed-order success included (it was refused)."""
    torch.manual_seed(0)
    save_behaviours(ReactiveNet(env=LINEAGE), tmp_path / "lin")
    d = fe_diagnostics(tmp_path / "lin", FEDiagnosticsConfig(episodes=2, inits=1, fixed_order_episodes=2))
    assert d.fixed_order_success is not None and 0.0 <= d.fixed_order_success <= 1.0
