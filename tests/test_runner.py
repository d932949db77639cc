"""The episode runner: phases, time-outs, noise, seeding (protocol §3)."""

import numpy as np

from introspect.env.expert import ExpertDriver, expert_command
from introspect.env.runner import EPISODE_STEPS, GRASP, REL_Z, DriverBase, EpisodeRunner, run_episodes
from introspect.env.seeds import EpisodeSeed


class Frozen(DriverBase):
    """Never moves: the approach phase can never complete."""

    def command(self, phase, net_input, obs, goal):
        return np.zeros(4, dtype=np.float32)


class Recorder(ExpertDriver):
    def __init__(self):
        super().__init__()
        self.events, self.inputs, self.obs = [], [], []

    def start_phase(self, phase, net_input):
        self.events.append(("start", phase))

    def command(self, phase, net_input, obs, goal):
        self.inputs.append(net_input.copy())
        self.obs.append(np.concatenate([obs, goal]))
        return super().command(phase, net_input, obs, goal)

    def end_phase(self, phase, completed):
        self.events.append(("end", phase, completed))


def test_expert_succeeds(runner):
    results = run_episodes(runner, ExpertDriver(), 20, seed=0)
    assert all(r.steps == EPISODE_STEPS for r in results)
    assert np.mean([r.success for r in results]) >= 0.95


def test_phases_in_order(runner):
    d = Recorder()
    r = runner.run(d, EpisodeSeed.derive(0, 0))
    assert r.completed == [True, True, True] or r.completed[:2] == [True, True]
    assert [e[:2] for e in d.events[:4]] == [("start", 0), ("end", 0), ("start", 1), ("end", 1)]


def test_never_finishing_driver_times_out_at_50(runner):
    steps = []
    r = runner.run(Frozen(), EpisodeSeed.derive(0, 1), on_step=lambda rec: steps.append(rec.step))
    assert r.completed == [False] and r.timed_out_in == "approach"
    assert r.steps == EPISODE_STEPS and steps[-1] == EPISODE_STEPS
    assert not r.success


def test_noise_only_on_network_input(env):
    clean, noisy = Recorder(), Recorder()
    EpisodeRunner(env, 0.0).run(clean, EpisodeSeed.derive(5, 0))
    EpisodeRunner(env, 0.1).run(noisy, EpisodeSeed.derive(5, 0))
    # the expert sees the true state, so both episodes are the same trajectory
    np.testing.assert_array_equal(np.array(clean.obs), np.array(noisy.obs))
    np.testing.assert_allclose(np.array(clean.inputs), np.array(clean.obs), atol=1e-6)
    diff = np.array(noisy.inputs) - np.array(noisy.obs)
    assert 0.005 < diff.std() < 0.015  # 0.1 * N(0, 0.1)


def test_same_seed_same_episode_different_seed_different(env):
    def trace(seed):
        d = Recorder()
        EpisodeRunner(env, 0.05).run(d, EpisodeSeed.derive(seed, 0))
        return np.array(d.inputs)

    a, b, c = trace(1), trace(1), trace(2)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_expert_grasp_turns_towards_block():
    obs = np.zeros(26)
    obs[25] = 0.2
    cmd = expert_command(GRASP, obs, np.zeros(3))
    assert cmd[3] > 0
    assert expert_command(0, obs, np.zeros(3))[3] == 0.0


class InputsAtDecisions(Recorder):
    def start_phase(self, phase, net_input):
        super().start_phase(phase, net_input)
        self.decision_inputs = getattr(self, "decision_inputs", []) + [net_input.copy()]

    def command(self, phase, net_input, obs, goal):
        self.phases = getattr(self, "phases", []) + [phase]
        return super().command(phase, net_input, obs, goal)


def test_approach_input_offset_edits_relative_z_after_approach_steps_only(runner):
    """The reference's hover edit: after each approach step the FE reads rel z + 0.03; the reset
    observation (the first decision) and the grasp phase's own steps are unedited."""
    plain, hover = InputsAtDecisions(), InputsAtDecisions()
    runner.run(plain, EpisodeSeed.derive(0, 0))
    edited = EpisodeRunner(runner.env, 0.0, approach_input_offset=0.03)
    edited.run(hover, EpisodeSeed.derive(0, 0))
    assert hover.phases == plain.phases  # the expert reads the true state: the same episode
    diff = np.array(hover.inputs) - np.array(plain.inputs)
    assert np.allclose(np.delete(diff, REL_Z, axis=1), 0.0)
    phases = np.array(plain.phases)
    first_grasp = int(np.flatnonzero(phases == GRASP)[0])
    np.testing.assert_allclose(diff[1:first_grasp + 1, REL_Z], 0.03, atol=1e-6)  # approach steps 2.. and grasp 1
    assert diff[0, REL_Z] == 0.0  # the reset observation
    assert np.allclose(diff[first_grasp + 1:, REL_Z], 0.0)
    np.testing.assert_allclose(hover.decision_inputs[1][REL_Z] - plain.decision_inputs[1][REL_Z], 0.03, atol=1e-6)
    assert np.array_equal(hover.decision_inputs[0], plain.decision_inputs[0])
    assert np.array_equal(hover.decision_inputs[2], plain.decision_inputs[2])


class Gripper(ExpertDriver):
    gripper = (0.05, -0.01, -0.01, -0.01)


def test_a_driver_sets_the_gripper_command_of_each_phase(runner):
    sent = []
    inner = runner.env.fast_step
    runner.env.fast_step = lambda a: (sent.append(a.copy()), inner(a))[1]
    try:
        runner.run(ExpertDriver(), EpisodeSeed.derive(0, 1))
        default = [a[3] for a in sent]
        sent.clear()
        runner.run(Gripper(), EpisodeSeed.derive(0, 1))
    finally:
        runner.env.fast_step = inner
    assert np.float32(-0.02) in np.float32(default)
    assert set(np.float32([a[3] for a in sent]).tolist()) == set(np.float32([0.05, -0.01]).tolist())
