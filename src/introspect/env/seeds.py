"""Every episode's random streams, derived from (run seed, episode index, stream) (protocol §3).

A stream separates episodes of different purposes within one run; the constants below are the streams of
every stage, in one registry, so that no two purposes that meet in one run share one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The streams of EpisodeSeed.derive: within one run, episodes of different purposes never share seeds (runs
# of different kinds may reuse a number: they never mix). Part of every recorded result: never renumber.
CLONING_STREAMS = (0, 1, 2)  # behaviour cloning: stage k's episodes (approach, grasp, retract)
CHOREOGRAPHER_TRAIN_STREAM = 0  # the choreographer's training episodes
EVAL_STREAM = 1  # the choreographer's greedy evaluations (always with EVAL_SEED) and the video
RECORDING_STREAM = 3  # the episodes whose activations are recorded
EXPERT_STREAM = 0  # the scripted expert's own evaluation episodes
BEHAVIOUR_EVAL_STREAM = 7  # the behaviours' fixed-order evaluation
BENCH_STREAM = 9  # the throughput measurement: physics and env-step episodes
BENCH_TRAINING_STREAM = 0  # the throughput measurement: cloning and training episodes
FE_DIAGNOSTICS_STREAM = 11  # the feature network's diagnostics: the expert episodes whose fc2 they read
FE_SEQUENCE_STREAM = 12  # the feature network's diagnostics: fixed behaviour sequences' episodes
MONITOR_STREAM = 13  # the internal-state monitor: never an episode anything was trained or evaluated on
EVAL_SEED = 2021  # the evaluation episodes are the same for every run, seed and variant


@dataclass(frozen=True)
class EpisodeSeed:
    """Every random stream of one episode, derived from (run seed, episode index, stream).

    Deriving rather than carrying RNG state makes any episode reproducible on its
    own: a resumed run replays exactly what an uninterrupted one would have.
    """

    env: int  # Gymnasium reset seed: block position, yaw and goal
    noise: int  # observation noise on the network input
    policy: int  # sampling in the learned heads and the choreographer

    @staticmethod
    def derive(seed: int, episode: int, stream: int = 0) -> EpisodeSeed:
        """``stream`` separates episodes of different purposes (the ``*_STREAM`` constants of this module)."""
        ss = np.random.SeedSequence([int(seed), int(stream), int(episode)])
        env, noise, policy = ss.generate_state(3, dtype=np.uint32)
        return EpisodeSeed(int(env), int(noise), int(policy))
