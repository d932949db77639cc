"""Reactive behaviours: networks, staged cloning, save/load (protocol §4)."""

import numpy as np
import pytest
import torch

from introspect.behaviours.cloning import CloningConfig, CloningDriver, _stage_optimizer, train_behaviours
from introspect.behaviours.driver import HeadsDriver
from introspect.behaviours.io import load_behaviours, save_behaviours
from introspect.behaviours.jobs import BehaviourEvaluationConfig, evaluate_behaviours
from introspect.behaviours.networks import FrozenPolicy, ReactiveNet
from introspect.env.seeds import EpisodeSeed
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


def test_fe_init_is_xavier_normal_by_default_and_pytorch_on_request():
    torch.manual_seed(0)
    net = ReactiveNet()
    for layer in (net.fc1, net.fc2):
        fan_out, fan_in = layer.weight.shape
        xavier = (2.0 / (fan_in + fan_out)) ** 0.5
        assert abs(layer.weight.std().item() / xavier - 1.0) < 0.10
    old = ReactiveNet("pytorch")  # kaiming-uniform(a=sqrt 5): std = 1 / sqrt(3 fan_in), far from Xavier for fc2
    assert abs(old.fc2.weight.std().item() - (1.0 / (3 * 128)) ** 0.5) < 0.01
    with pytest.raises(ValueError, match="unknown FE init"):
        ReactiveNet("zeros")


def test_approach_input_offset_travels_with_the_weights(tmp_path):
    net = ReactiveNet(approach_input="hover")
    assert FrozenPolicy(net).approach_input_offset == pytest.approx(0.03)
    save_behaviours(net, tmp_path)
    assert load_behaviours(tmp_path).approach_input_offset.item() == pytest.approx(0.03)
    legacy = {k: v for k, v in ReactiveNet().state_dict().items() if k != "approach_input_offset"}
    torch.save(legacy, tmp_path / "old.pt")  # cloned before the convention was stored: the true input
    assert load_behaviours(tmp_path / "old.pt").approach_input_offset.item() == 0.0


def _adam_steps(opt):
    return max(int(s["step"]) for s in opt.state.values())


@pytest.mark.parametrize("per_dimension, steps_per_env_step", [(True, 3), (False, 1)])
def test_retract_stage_takes_one_adam_step_per_action_dimension(runner, per_dimension, steps_per_env_step):
    torch.manual_seed(0)
    net = ReactiveNet()
    opt = _stage_optimizer(net, 2, 1e-3)
    driver = CloningDriver(net, 2, opt, per_dimension=per_dimension)
    runner.run(driver, EpisodeSeed.derive(0, 0))
    assert driver.losses
    assert _adam_steps(opt) == steps_per_env_step * len(driver.losses)


def test_unclipped_targets_are_six_times_the_target_vector():
    """Far from the block the expert's command is clipped to 1; the unclipped target is 6 t itself."""
    from introspect.env.runner import phase_target

    torch.manual_seed(0)
    obs = np.zeros(26, dtype=np.float32)
    obs[6:9] = [0.3, -0.2, 0.0]  # block 30 cm away in x: 6 t = 1.8
    goal = np.zeros(3, dtype=np.float32)
    x = np.zeros(29, dtype=np.float32)
    losses = {}
    for unclipped in (False, True):
        net = ReactiveNet()
        for p in net.parameters():
            p.data.zero_()  # action = tanh(0 + 1 * eps) with eps drawn from the seeded generator
        driver = CloningDriver(net, 0, _stage_optimizer(net, 0, 0.0), unclipped=unclipped)
        driver.start_episode(EpisodeSeed(0, 0, 7))
        action = driver.command(0, x, obs, goal)[:3].copy()
        losses[unclipped] = driver.losses[-1]
        target = 6 * phase_target(0, obs, goal) if unclipped else np.clip(6 * phase_target(0, obs, goal), -1, 1)
        assert losses[unclipped] == pytest.approx(float(((action - target) ** 2).sum()), rel=1e-5)
    assert losses[True] > losses[False]


@pytest.mark.parametrize("grasp_gripper", ["ours", "reference"])
def test_the_grasp_phase_closes_as_each_stage_of_the_chosen_cloning_did(runner, monkeypatch, grasp_gripper):
    """The reference closes at -0.02 in its approach stage's grasp phase, at -0.01 in its grasp and retract
    stages'; ours at the expert's -0.02 in all three. The runner sends the driver's command to the env (the
    grasp and retract stages' episodes reach the grasp phase: the expert approaches)."""
    torch.manual_seed(0)
    net = ReactiveNet()
    sent: list[float] = []
    step = runner.env.fast_step
    monkeypatch.setattr(runner.env, "fast_step", lambda action: (sent.append(float(action[3])), step(action))[1])
    for stage in range(3):
        driver = CloningDriver(net, stage, _stage_optimizer(net, stage, 0.0),
                               reference_gripper=grasp_gripper == "reference")
        want = -0.01 if grasp_gripper == "reference" and stage > 0 else -0.02
        assert driver.gripper[1] == want and driver.gripper[0] == 0.05 and driver.gripper[2:] == (-0.01, -0.01)
        if stage > 0:
            sent.clear()
            runner.run(driver, EpisodeSeed(0, 0, 0))
            closing = [g for g in sent if g < 0]  # the grasp phase's command, then the retract's and hold's -0.01
            assert closing[0] == pytest.approx(want), (stage, closing[:3])  # float32
    assert CloningConfig().grasp_gripper == "ours"
