"""The choreographer: A2C arithmetic, decisions, time-outs, determinism, resume (protocol §5)."""

import json
import math
import shutil

import numpy as np
import pytest
import torch

from introspect.behaviours.networks import FrozenPolicy, ReactiveNet
from introspect.choreographer import train as train_mod
from introspect.choreographer.actor_critic import ActorCritic, a2c_losses
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.readouts import make_readout
from introspect.choreographer.train import ChoreographerDriver, a2c_update, make_learner, train_choreographer
from introspect.env.runner import GRIPPER
from introspect.env.seeds import EpisodeSeed
from introspect.errors import UsageError


def test_a2c_losses_hand_computed():
    gamma, tau = 0.9, 1.0
    rewards = [1.0, 1.0, -1.0]
    v = [torch.tensor(x, requires_grad=True) for x in (0.5, 0.2, -0.1)]
    lp = [torch.tensor(-0.1), torch.tensor(-0.2), torch.tensor(-0.3)]
    pl, vl = a2c_losses(rewards, v, lp, gamma, tau)
    # returns: R3 = -1, R2 = 1 + 0.9 * -1 = 0.1, R1 = 1 + 0.9 * 0.1 = 1.09
    exp_vl = 0.5 * ((1.09 - 0.5) ** 2 + (0.1 - 0.2) ** 2 + (-1 + 0.1) ** 2)
    # deltas: d3 = -1 - (-0.1) = -0.9; d2 = 1 + 0.9*(-0.1) - 0.2 = 0.71; d1 = 1 + 0.9*0.2 - 0.5 = 0.68
    g3 = -0.9
    g2 = 0.71 + 0.9 * g3
    g1 = 0.68 + 0.9 * g2
    exp_pl = -(-0.1 * g1 + -0.2 * g2 + -0.3 * g3)
    assert vl.item() == pytest.approx(exp_vl, abs=1e-6)
    assert pl.item() == pytest.approx(exp_pl, abs=1e-6)
    vl.backward()
    assert v[0].grad.item() == pytest.approx(-(1.09 - 0.5), abs=1e-6)


def _still_net():
    """Heads that output exactly 0: the robot never moves, the approach times out."""
    net = ReactiveNet()
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        for i in range(3):
            for layer in net.head(i).log_std.values():
                layer.bias.fill_(-20.0)
    return net


def test_time_out_stop_rule_ends_the_decisions(runner):
    torch.manual_seed(0)
    readout = make_readout("bbrl")
    model = ActorCritic(readout.d_in)
    d = ChoreographerDriver(FrozenPolicy(_still_net()), readout, model, "greedy", learn=True,
                            decides_after_timeout=False)
    r = runner.run(d, EpisodeSeed.derive(0, 0))
    assert r.timed_out_in == "approach" and r.steps == 50
    assert d.rewards == [-1.0] and len(d.choices) == 1 and len(d.values) == 1


def test_time_out_reference_rule_takes_every_decision_and_a2c_by_hand(runner):
    """Reference: after a time-out in approach the grasp and retract decisions are still taken
    (no steps), rewarded -1, -1 (phases not completed) and -1 (no success)."""
    torch.manual_seed(0)
    cfg = ChoreographerConfig()
    assert cfg.timeout_decisions == "reference" and cfg.init == "reference"  # the defaults
    readout, model, params, opt = make_learner(cfg, None)
    d = ChoreographerDriver(FrozenPolicy(_still_net()), readout, model, "greedy", learn=True)
    r = runner.run(d, EpisodeSeed.derive(0, 0))
    assert r.timed_out_in == "approach" and r.steps == 50 and r.completed == [False]
    assert d.rewards == [-1.0, -1.0, -1.0] and len(d.choices) == 3 and len(d.values) == 3
    v = [x.item() for x in d.values]
    lp = [x.item() for x in d.log_probs]
    # returns (gamma 0.9): R3 = -1, R2 = -1 + 0.9 * -1 = -1.9, R1 = -1 + 0.9 * -1.9 = -2.71
    R = [-2.71, -1.9, -1.0]
    exp_value = 0.5 * sum((R[i] - v[i]) ** 2 for i in range(3))
    # GAE (tau 1): delta_i = r_i + 0.9 V_{i+1} - V_i (V after the last = 0)
    d3 = -1.0 - v[2]
    d2 = -1.0 + 0.9 * v[2] - v[1]
    d1 = -1.0 + 0.9 * v[1] - v[0]
    g3 = d3
    g2 = d2 + 0.9 * g3
    g1 = d1 + 0.9 * g2
    exp_policy = -(lp[0] * g1 + lp[1] * g2 + lp[2] * g3)
    pl, vl = a2c_losses(d.rewards, d.values, d.log_probs, cfg.gamma, cfg.tau)
    assert vl.item() == pytest.approx(exp_value, abs=1e-5)
    assert pl.item() == pytest.approx(exp_policy, abs=1e-5)
    losses = a2c_update(cfg, d, params, opt)
    assert losses.total.item() == pytest.approx(exp_policy + 0.5 * exp_value, abs=1e-5)
    assert losses.policy.item() == pytest.approx(exp_policy, abs=1e-5)


def test_reference_init_keeps_lstm_and_bias_defaults():
    torch.manual_seed(0)
    ref = ActorCritic(40)
    torch.manual_seed(0)
    old = ActorCritic(40, init="xavier_all")
    bound = 1 / math.sqrt(32)  # PyTorch's LSTMCell default: U(-1/sqrt(hidden), 1/sqrt(hidden))
    assert ref.lstm.weight_ih.abs().max() <= bound and ref.lstm.bias_ih.abs().max() > 0
    assert ref.actor.bias.abs().max() > 0 and ref.critic.bias.abs().max() > 0  # Linear's default biases
    assert ref.actor.weight.std().item() == pytest.approx(math.sqrt(2 / (32 + 3)), rel=0.35)  # Xavier-normal
    assert old.actor.bias.abs().max() == 0 and old.lstm.bias_hh.abs().max() == 0
    assert old.lstm.weight_ih.abs().max() > bound  # Xavier on the LSTM too
    with pytest.raises(ValueError, match="unknown init"):
        ActorCritic(40, init="nope")


def test_greedy_vs_sample():
    torch.manual_seed(0)
    readout = make_readout("bbrl")
    model = ActorCritic(readout.d_in)
    with torch.no_grad():
        model.actor.weight.zero_()
        model.actor.bias.copy_(torch.tensor([0.0, 1.0, 0.0]))
    x = np.zeros(29, dtype=np.float32)
    picks = {}
    for sel in ("greedy", "sample"):
        d = ChoreographerDriver(FrozenPolicy(ReactiveNet()), readout, model, sel, learn=False)
        d.start_episode(EpisodeSeed.derive(0, 0))
        picks[sel] = []
        for _ in range(600):
            d.state = model.initial_state()
            d.start_phase(0, x)
            picks[sel].append(d.behaviour)
    assert set(picks["greedy"]) == {1}
    freq = np.bincount(picks["sample"], minlength=3) / 600
    p1 = math.e / (2 + math.e)
    assert set(picks["sample"]) == {0, 1, 2} and abs(freq[1] - p1) < 0.08


def _cfg(**kw):
    base = dict(variant="bbrl", episodes=6, eval_every=2, eval_episodes=2, seed=1)
    base.update(kw)
    return ChoreographerConfig(**base)


def test_same_seed_identical_csvs_and_resume_after_interrupt(tmp_path, monkeypatch):
    torch.manual_seed(0)
    net = ReactiveNet()
    train_choreographer(_cfg(), tmp_path / "a", net, progress=False)
    train_choreographer(_cfg(), tmp_path / "b", net, progress=False)
    for f in ("train.csv", "eval.csv"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    assert len((tmp_path / "a" / "train.csv").read_text().splitlines()) == 7
    assert (tmp_path / "a" / "eval.csv").read_text().splitlines()[0] == "episode,success"

    calls = {"n": 0}
    real = train_mod.evaluate

    def interrupting(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(train_mod, "evaluate", interrupting)
    with pytest.raises(KeyboardInterrupt):
        train_choreographer(_cfg(), tmp_path / "c", net, progress=False)
    assert (tmp_path / "c" / "checkpoint.pt").exists() and not (tmp_path / "c" / "result.json").exists()
    monkeypatch.setattr(train_mod, "evaluate", real)
    train_choreographer(_cfg(), tmp_path / "c", net, progress=False)
    for f in ("train.csv", "eval.csv"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "c" / f).read_bytes()


def test_config_validation_and_mismatch(tmp_path):
    net = ReactiveNet()
    with pytest.raises(UsageError, match="unknown variant"):
        train_choreographer(_cfg(variant="nope"), tmp_path / "x", net, progress=False)
    with pytest.raises(UsageError, match="larger than"):
        train_choreographer(_cfg(eval_every=10), tmp_path / "x", net, progress=False)
    with pytest.raises(UsageError, match="needs a trained VAE"):
        train_choreographer(_cfg(variant="means"), tmp_path / "x", net, progress=False)
    assert not (tmp_path / "x").exists()
    train_choreographer(_cfg(episodes=2), tmp_path / "y", net, progress=False)
    with pytest.raises(UsageError, match=r"different run \(differs in --episodes\)"):
        train_choreographer(_cfg(episodes=4), tmp_path / "y", net, progress=False)


def test_entropy_bonus_enters_the_loss_and_needs_the_drivers_entropies(runner):
    losses, entropies = [], []
    for coef in (0.0, 0.5):
        cfg = ChoreographerConfig(entropy_coef=coef)
        torch.manual_seed(0)
        readout, model, params, opt = make_learner(cfg, None)
        with torch.no_grad():
            model.actor.bias.copy_(torch.tensor([0.0, 1.0, 0.0]))  # not uniform: the entropy is below its maximum
        d = ChoreographerDriver(FrozenPolicy(_still_net()), readout, model, "greedy", learn=True, entropy=coef > 0)
        runner.run(d, EpisodeSeed.derive(0, 0))
        assert len(d.entropies) == (3 if coef else 0)  # three decisions: the time-out does not stop them
        losses.append(a2c_update(cfg, d, params, opt).total.item())
        entropies += [e.item() for e in d.entropies]
    assert all(0.0 < e < math.log(3) for e in entropies)
    assert losses[1] == pytest.approx(losses[0] - 0.5 * sum(entropies), abs=1e-5)
    cfg = ChoreographerConfig(entropy_coef=0.5)
    readout, model, params, opt = make_learner(cfg, None)
    d = ChoreographerDriver(FrozenPolicy(_still_net()), readout, model, "greedy", learn=True)  # no entropies kept
    runner.run(d, EpisodeSeed.derive(0, 0))
    with pytest.raises(ValueError, match="entropy=True"):
        a2c_update(cfg, d, params, opt)


def test_bbrl_scaled_reads_fc2_standardised_with_the_vaes_statistics():
    from introspect.introspection.vae import VAE

    vae = VAE()
    with torch.no_grad():
        vae.input_mean.copy_(torch.linspace(-1, 1, 256))
        vae.input_std.copy_(torch.linspace(0.5, 2, 256))
    readout = make_readout("bbrl_scaled", vae)
    assert readout.d_in == 128 and not list(readout.parameters())  # nothing to fine-tune
    fc1, fc2 = torch.randn(128), torch.randn(128)
    torch.testing.assert_close(readout(fc1, fc2), (fc2 - vae.input_mean[128:]) / vae.input_std[128:])
    with pytest.raises(ValueError, match="needs a trained VAE"):
        make_readout("bbrl_scaled")


def test_tensorboard_curves_beside_the_csvs(tmp_path):
    ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    train_choreographer(_cfg(episodes=4), tmp_path / "run", ReactiveNet(), progress=False)
    acc = ea.EventAccumulator(str(tmp_path / "run" / "tb"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"train/success", "train/reward", "value/approach", "value/grasp", "value/retract", "loss/policy",
            "loss/value", "eval/success"} <= tags
    rows = (tmp_path / "run" / "train.csv").read_text().splitlines()[1:]
    assert [e.value for e in acc.Scalars("train/reward")] == [float(r.split(",")[1]) for r in rows]
    assert [e.step for e in acc.Scalars("eval/success")] == [2, 4]


@pytest.mark.parametrize("phase_commands", ["reference", "ours"])
def test_phase_commands_yaw_only_from_the_grasp_head_in_the_grasp_phase(phase_commands):
    torch.manual_seed(0)
    readout = make_readout("bbrl")
    model = ActorCritic(readout.d_in)
    with torch.no_grad():  # the grasp head, chosen at every decision point
        model.actor.weight.zero_()
        model.actor.bias.copy_(torch.tensor([0.0, 1.0, 0.0]))
    d = ChoreographerDriver(FrozenPolicy(ReactiveNet()), readout, model, "greedy", learn=False,
                            phase_commands=phase_commands)
    d.start_episode(EpisodeSeed.derive(0, 0))
    x, obs, goal = np.full(29, 0.1, dtype=np.float32), np.zeros(26), np.zeros(3)
    yaw = {}
    for phase in range(3):
        d.start_phase(phase, x)
        assert d.behaviour == 1
        yaw[phase] = float(d.command(phase, x, obs, goal)[3])
    assert yaw[1] != 0.0
    if phase_commands == "reference":
        assert yaw[0] == 0.0 and yaw[2] == 0.0
        assert d.gripper[1] == pytest.approx(-0.01)
    else:
        assert yaw[0] != 0.0 and yaw[2] != 0.0
        assert d.gripper == GRIPPER  # the runner's default, the cloning expert's -0.02


def test_diagnostic_fc2_readouts():
    from introspect.introspection.vae import VAE

    fc1, fc2 = torch.rand(128), torch.rand(128)
    torch.testing.assert_close(make_readout("bbrl", fc2_gain=3.0)(fc1, fc2), 3.0 * fc2)
    vae = VAE()
    with torch.no_grad():
        vae.input_mean.copy_(torch.arange(256, dtype=torch.float32) / 256)
    torch.testing.assert_close(make_readout("bbrl", vae, fc2_centre=True)(fc1, fc2), fc2 - vae.input_mean[128:])
    assert type(make_readout("bbrl")).__name__ == "FeatureReadout"  # no diagnostic: the plain readout
    with pytest.raises(ValueError, match="fc2_centre"):
        make_readout("bbrl", fc2_centre=True)
    with pytest.raises(ValueError, match="diagnostic of the bbrl readout"):
        ChoreographerConfig(variant="means", fc2_gain=2.0).validate()
    assert ChoreographerConfig(fc2_centre=True).uses_vae() and not ChoreographerConfig().uses_vae()


# ----------------------------------------------------------------------------- the run's files, as read
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished two-episode run; tests copy it before changing its files."""
    out = tmp_path_factory.mktemp("finished") / "run"
    torch.manual_seed(0)
    train_choreographer(_cfg(episodes=2, eval_every=1, eval_episodes=1), out, ReactiveNet(), progress=False,
                        tensorboard=False)
    return out


def _rewrite(path, change):
    path.write_text(json.dumps(change(json.loads(path.read_text()))))


def test_result_json_keeps_the_bytes_of_the_dict_it_was(tmp_path, finished_run):
    """Finished runs on disk hold the old dict's result.json: the record writes exactly those bytes."""
    from introspect.choreographer.records import RunResult, read_run_result
    from introspect.fileio import atomic_write_json

    for noise in (0, 0.1):  # a library caller's int noise stays an int, as it did
        old = {"variant": "bbrl", "seed": 1, "noise": noise, "episodes": 2, "final_success": 0.5, "out": "r"}
        atomic_write_json(tmp_path / "old.json", old)
        atomic_write_json(tmp_path / "new.json", RunResult(**old).to_json())
        assert (tmp_path / "old.json").read_bytes() == (tmp_path / "new.json").read_bytes()
    result = read_run_result(finished_run)
    last = float((finished_run / "eval.csv").read_text().splitlines()[-1].split(",")[1])
    assert result == RunResult("bbrl", 1, 0.0, 2, last, str(finished_run))
    assert train_choreographer(_cfg(episodes=2, eval_every=1, eval_episodes=1), finished_run, ReactiveNet(),
                               progress=False) == result  # a finished run returns its result.json, read back
    assert list(result.to_json()) == ["variant", "seed", "noise", "episodes", "final_success", "out"]  # the CLI's
    run = shutil.copytree(finished_run, tmp_path / "bad")
    _rewrite(run / "result.json", lambda r: {**r, "final_success": "1.0"})
    with pytest.raises(UsageError, match=r"result\.json: final_success must be a number, got '1\.0'"):
        read_run_result(run)
    _rewrite(run / "result.json", lambda r: {**r, "final_success": 1.0, "extra": 1})
    with pytest.raises(UsageError, match=r"result\.json: .*unknown field\(s\) extra"):
        read_run_result(run)


def test_run_config_as_read(tmp_path, finished_run):
    from introspect.choreographer.config import read_run_config

    assert read_run_config(finished_run) == _cfg(episodes=2, eval_every=1, eval_episodes=1)
    run = shutil.copytree(finished_run, tmp_path / "run")
    config = run / "config.json"
    _rewrite(config, lambda c: {k: v for k, v in c.items() if k != "phase_commands"})
    assert read_run_config(run).phase_commands == "ours"  # runs from before the field used our commands
    for change, needle in [(lambda c: {k: v for k, v in c.items() if k != "episodes"}, "episodes is missing"),
                           (lambda c: {**c, "episodes": 2.5}, "episodes must be an integer, got 2.5"),
                           (lambda c: {**c, "noise": True}, "noise must be a number, got True"),
                           (lambda c: {**c, "noise": 2}, "noise 2 is more than the limit 1"),
                           (lambda c: {**c, "fc2_centre": "yes"}, "fc2_centre must be true or false"),
                           (lambda c: {**c, "variant": "nope"}, "unknown variant 'nope'")]:
        odd = shutil.copytree(finished_run, tmp_path / "odd")
        _rewrite(odd / "config.json", change)
        with pytest.raises(UsageError) as err:
            read_run_config(odd)
        assert str(err.value).startswith(f"{odd / 'config.json'}: ") and needle in str(err.value)
        assert type(err.value) is UsageError  # not a ConfigError, which the CLI would name as a flag
        shutil.rmtree(odd)


def test_an_old_runs_config_renders_with_our_phase_commands(tmp_path, finished_run, monkeypatch):
    from introspect.choreographer import trained
    from introspect.experiments import video as render

    run = shutil.copytree(finished_run, tmp_path / "run")
    _rewrite(run / "config.json", lambda c: {k: v for k, v in c.items() if k != "phase_commands"})
    seen = []
    real = trained.ChoreographerDriver

    def driver(*args, **kwargs):
        seen.append(kwargs["phase_commands"])
        return real(*args, **kwargs)

    monkeypatch.setattr(trained, "ChoreographerDriver", driver)
    out = render.render_episode(tmp_path / "x.gif", run_dir=run, config=render.RenderConfig(size=(32, 24)))
    assert seen == ["ours"] and out["frames"] > 0 and (tmp_path / "x.gif").stat().st_size > 0


def test_render_given_a_variants_folder_names_the_runs_inside(tmp_path, finished_run):
    from introspect.experiments import video as render

    variant = tmp_path / "bbrl"
    for seed in (0, 1):
        shutil.copytree(finished_run, variant / f"seed_{seed}")
    with pytest.raises(UsageError, match=r"not a run folder but holds runs: seed_0, seed_1; give one of them") as err:
        render.render_episode(tmp_path / "x.gif", run_dir=variant)
    assert str(variant / "seed_0") in str(err.value) and not (tmp_path / "x.gif").exists()


def test_a_nan_final_success_makes_the_run_incomplete(tmp_path, finished_run):
    from introspect.experiments.analysis.results import RunLoadError, load_run

    assert load_run(finished_run).eval_episodes.tolist() == [1, 2]
    run = shutil.copytree(finished_run, tmp_path / "run")
    _rewrite(run / "result.json", lambda r: {**r, "final_success": float("nan")})
    with pytest.raises(RunLoadError, match="final success is nan") as err:
        load_run(run)
    assert err.value.incomplete
    _rewrite(run / "config.json", lambda c: {k: v for k, v in c.items() if k != "eval_every"})
    with pytest.raises(RunLoadError, match=r"config\.json: eval_every is missing"):
        load_run(run)
