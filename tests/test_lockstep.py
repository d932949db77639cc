"""Lockstep play (``run_lockstep``): many episodes on many envs, one batched forward per step."""

import numpy as np
import pytest
import torch

from introspect.behaviours.driver import HeadsDriver, HeadsLanes
from introspect.behaviours.io import load_behaviours
from introspect.behaviours.networks import FrozenPolicy
from introspect.choreographer.actor_critic import ActorCritic
from introspect.choreographer.readouts import make_readout
from introspect.choreographer.train import ChoreographerDriver, ChoreographerLanes, evaluate
from introspect.env.expert import ExpertDriver
from introspect.env.lockstep import run_lockstep
from introspect.env.runner import CommandRequest, EpisodeRunner, make_env
from introspect.env.seeds import EpisodeSeed


class ExpertLanes:
    """The expert on every lane, answered one lane at a time: lockstep must then replay sequential play."""

    def __init__(self, lanes):
        self.lanes = [ExpertDriver() for _ in range(lanes)]
        self.decisions = []

    def lane(self, i):
        return self.lanes[i]

    def decide(self, lanes, requests):
        self.decisions.append(len(lanes))
        for lane, request in zip(lanes, requests):
            self.lanes[lane].start_phase(request.phase, request.net_input)

    def commands(self, lanes, requests):
        assert all(isinstance(r, CommandRequest) for r in requests)
        return np.stack([self.lanes[lane].command(*r).copy() for lane, r in zip(lanes, requests)])


def _outcome(r):
    return r.success, r.completed, r.phase_steps, r.steps


@pytest.fixture(scope="module")
def runners():
    return [EpisodeRunner(make_env(), 0.05) for _ in range(4)]


def test_lockstep_replays_sequential_play_exactly_with_a_per_lane_driver(runners):
    """7 episodes on 4 lanes (lanes take new episodes as theirs end): every outcome, in seed order."""
    seeds = [EpisodeSeed.derive(3, i) for i in range(7)]
    lanes = ExpertLanes(4)
    together = run_lockstep(runners, lanes, seeds)
    alone = [runners[0].run(ExpertDriver(), s) for s in seeds]
    assert [_outcome(r) for r in together] == [_outcome(r) for r in alone]
    assert sum(r.success for r in alone) >= 5  # the expert works: the comparison is not of failures
    assert max(lanes.decisions) > 1  # decisions were batched across lanes


def test_batched_actions_equal_one_row_actions():
    policy = FrozenPolicy(load_behaviours())
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(6, 29, generator=gen)
    eps = torch.randn(6, 4, generator=gen)
    behaviours = np.array([0, 1, 2, 1, 0, 2])
    out = policy.batch_actions(behaviours, x.numpy(), eps.numpy(), np.zeros((6, 4), dtype=np.float32))
    for k, b in enumerate(behaviours):
        d = policy.dims[b]
        one = policy.act(b, policy.feature_layers(x[k])[1], eps[k, :d]).numpy()
        np.testing.assert_allclose(out[k, :d], one, atol=1e-5)
        assert d == 4 or out[k, 3] == 0.0


def test_heads_lanes_draw_each_lanes_own_noise_and_agree_with_sequential_play():
    """Each lane draws from its own generator, as HeadsDriver does: the first steps' commands of
    lockstep and sequential play agree to float rounding (later steps may drift with the contacts)."""
    policy = FrozenPolicy(load_behaviours())
    seeds = [EpisodeSeed.derive(1, i) for i in range(3)]
    first = {}

    def keep(tag):
        def on_step(rec):
            if rec.step <= 3:
                first.setdefault(tag, []).append(rec.command.copy())
        return on_step

    for i, s in enumerate(seeds):
        EpisodeRunner(make_env(), 0.0).run(HeadsDriver(policy), s, on_step=keep(("alone", i)))
    lanes = HeadsLanes(policy, 3)
    together_runners = [EpisodeRunner(make_env(), 0.0) for _ in range(3)]
    plays = [r.play(lanes.lane(i), s, keep(("together", i))) for i, (r, s) in enumerate(zip(together_runners, seeds))]
    requests = [next(p) for p in plays]
    for _ in range(3):  # three steps by hand: decisions, then commands
        while any(not isinstance(r, CommandRequest) for r in requests):
            idx = [i for i, r in enumerate(requests) if not isinstance(r, CommandRequest)]
            lanes.decide(idx, [requests[i] for i in idx])
            for i in idx:
                requests[i] = next(plays[i])
        cmds = lanes.commands([0, 1, 2], requests)
        requests = [p.send(cmds[i]) for i, p in enumerate(plays)]
    for i in range(3):
        np.testing.assert_allclose(np.array(first[("together", i)]), np.array(first[("alone", i)]), atol=1e-5)
    assert not np.allclose(first[("together", 0)], first[("together", 1)])  # different episodes, different draws


def _choreographer(variant="bbrl", net=None):
    torch.manual_seed(0)
    readout = make_readout(variant)
    model = ActorCritic(readout.d_in)
    return ChoreographerDriver(FrozenPolicy(net or load_behaviours()), readout, model, "greedy", learn=False)


def test_choreographer_lanes_take_the_sequential_drivers_decisions():
    """Greedy decisions in lockstep, on lanes whose episodes time out (every decision is taken, the
    reference's rule) and on real episodes: the same choices and outcomes as one episode at a time."""
    from tests.test_choreographer import _still_net

    for net in (_still_net(), None):
        template = _choreographer(net=net)
        seeds = [EpisodeSeed.derive(2, i) for i in range(5)]
        runners = [EpisodeRunner(make_env(), 0.0, template.policy.approach_input_offset) for _ in range(3)]
        lanes = ChoreographerLanes(template, 3)
        choices = {}
        def keeping(d, start, kept):  # keep each episode's choices when it ends (lanes are reused)
            def start_episode(seed):
                start(seed)
                d.seed = seed

            def end_episode(result):
                kept[d.seed] = list(d.choices)

            return start_episode, end_episode

        for driver in lanes.lanes:
            driver.start_episode, driver.end_episode = keeping(driver, driver.start_episode, choices)
        together = run_lockstep(runners, lanes, seeds)
        for s, r in zip(seeds, together):
            alone = runners[0].run(template, s)
            assert (r.completed, r.success) == (alone.completed, alone.success)
            assert choices[s] == template.choices and len(choices[s]) == 3  # time-outs still decide thrice


def test_evaluate_is_deterministic_and_needs_no_gradient():
    template = _choreographer()
    runners = [EpisodeRunner(make_env(), 0.0, template.policy.approach_input_offset) for _ in range(3)]
    before = [p.detach().clone() for p in template.model.parameters()]
    first, second = evaluate(template, runners, 5), evaluate(template, runners, 5)
    assert first == second and 0.0 <= first <= 1.0
    assert all(torch.equal(a, b) for a, b in zip(before, template.model.parameters()))
