"""Reactive behaviours: networks, staged cloning, save/load (SPEC §4)."""

import numpy as np
import pytest
import torch

from introspect.behaviours.cloning import CloningConfig, CloningDriver, _stage_optimizer, train_behaviours
from introspect.behaviours.driver import HeadsDriver
from introspect.behaviours.jobs import BehaviourEvaluationConfig, evaluate_behaviours
from introspect.behaviours.io import load_behaviours, save_behaviours
from introspect.behaviours.networks import FrozenPolicy, ReactiveNet
from introspect.env.runner import EpisodeSeed
from introspect.errors import UsageError


def test_module_names_and_shapes():
    net = ReactiveNet()
    names = dict(net.named_children())
    assert list(names) == ["fc1", "fc2", "approach", "grasp", "retract"]
    assert net.fc1.weight.shape == (128, 29) and net.fc2.weight.shape == (128, 128)
    assert net.approach.dims == ("x", "y", "z") and net.grasp.dims == ("x", "y", "z", "yaw")
    assert net.grasp.mean["yaw"].weight.shape == (1, 128)
    mean, log_std = net.grasp(torch.zeros(128))
    assert mean.shape == (4,) and log_std.shape == (4,)
    out = net.act(1, torch.zeros(128), torch.zeros(4))
    assert out.shape == (4,) and (out.abs() < 1).all()


def test_frozen_policy_matches_network():
    torch.manual_seed(0)
    net = ReactiveNet()
    pol = FrozenPolicy(net)
    x = torch.randn(29)
    torch.testing.assert_close(pol.feature_layers(x)[1], net.features(x))
    eps = torch.randn(4)
    torch.testing.assert_close(pol.act(1, net.features(x), eps), net.act(1, net.features(x), eps))


@pytest.mark.parametrize("stage", [1, 2])
def test_later_stages_leave_feature_network_bit_identical(runner, stage):
    torch.manual_seed(0)
    net = ReactiveNet()
    fe_before = [p.detach().clone() for p in net.feature_parameters()]
    head_before = [p.detach().clone() for p in net.head(stage).parameters()]
    driver = CloningDriver(net, stage, _stage_optimizer(net, stage, 1e-3))
    for i in range(2):
        runner.run(driver, EpisodeSeed.derive(0, i))
    assert driver.losses, "the learner never drove its phase"
    for a, b in zip(fe_before, net.feature_parameters()):
        assert torch.equal(a, b)
    assert any(not torch.equal(a, b) for a, b in zip(head_before, net.head(stage).parameters()))


def test_short_cloning_run_lowers_the_loss(runner):
    torch.manual_seed(0)
    net = ReactiveNet()
    driver = CloningDriver(net, 0, _stage_optimizer(net, 0, 1e-3))
    losses = []
    for i in range(25):
        runner.run(driver, EpisodeSeed.derive(1, i))
        losses.append(np.mean(driver.losses))
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_save_load_round_trip_same_actions(tmp_path, runner):
    torch.manual_seed(3)
    net = ReactiveNet()
    save_behaviours(net, tmp_path)
    loaded = load_behaviours(tmp_path)
    for a, b in zip(net.state_dict().values(), loaded.state_dict().values()):
        assert torch.equal(a, b)

    def trace(n):
        acts = []
        drv = HeadsDriver(FrozenPolicy(n))
        runner.run(drv, EpisodeSeed.derive(9, 0), on_step=lambda r: acts.append(r.command.copy()))
        return np.array(acts)

    np.testing.assert_array_equal(trace(net), trace(loaded))


def test_bad_weights_files(tmp_path):
    with pytest.raises(UsageError, match="not found"):
        load_behaviours(tmp_path / "nope")
    bad = tmp_path / "corrupt"
    bad.mkdir()
    (bad / "behaviours.pt").write_bytes(b"not a torch file at all")
    with pytest.raises(UsageError, match="not a valid"):
        load_behaviours(bad)
    wrong = tmp_path / "wrong"
    wrong.mkdir()
    torch.save({"fc1.weight": torch.zeros(3, 3)}, wrong / "behaviours.pt")
    with pytest.raises(UsageError, match="does not match"):
        load_behaviours(wrong)


def test_train_behaviours_tiny_and_resume_is_complete(tmp_path):
    cfg = CloningConfig(episodes=(2, 2, 2), seed=0, checkpoint_every=1)
    r = train_behaviours(cfg, tmp_path / "b", progress=False)
    assert r["status"] == "trained"
    assert (tmp_path / "b" / "behaviours.pt").exists() and not (tmp_path / "b" / "checkpoint.pt").exists()
    log = (tmp_path / "b" / "log.csv").read_text().splitlines()
    assert log[0] == "stage,episode,loss,success" and len(log) == 7
    assert train_behaviours(cfg, tmp_path / "b", progress=False)["status"] == "complete"
    with pytest.raises(UsageError, match="different run"):
        train_behaviours(CloningConfig(episodes=(2, 2, 3)), tmp_path / "b", progress=False)
    net = load_behaviours(tmp_path / "b")
    out = evaluate_behaviours(net, BehaviourEvaluationConfig(episodes=2, seed=1))
    assert out["episodes"] == 2
