"""A choreographer run's hyperparameters (protocol §5), one dataclass: the options of
``introspect train-choreographer``, and how a finished run's ``config.json`` reads back as them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, ClassVar

from introspect.choreographer import INITS, VAE_VARIANTS, VARIANTS
from introspect.env.options import block_yaw_option, cross_env_option, goal_option
from introspect.errors import UsageError
from introspect.options import (
    Config,
    ConfigError,
    FieldName,
    episodes_option,
    lr_option,
    noise_option,
    option,
    seed_option,
)
from introspect.protocol import EVAL_EPISODES, EVAL_EVERY, TRAINING_EPISODES
from introspect.records import scalar_problem
from introspect.rundir import CONFIG_FILE, read_config

TIMEOUT_DECISIONS = ("reference", "stop")
PHASE_COMMANDS = ("reference", "ours")


@dataclass
class ChoreographerConfig(Config):
    """One actor-critic run: the options of ``introspect train-choreographer``, one field each."""

    # fields added since runs were first recorded, and the value every earlier run had: a config.json
    # without them is the same run as one with these values (resumed, skipped as done)
    EARLIER_VALUES: ClassVar[dict[str, Any]] = {"goal": "random", "block_yaw": "symmetric", "cross_env": False}

    variant: str = option("bbrl", "actor-critic input (protocol §6)", choices=VARIANTS)
    episodes: int = episodes_option(TRAINING_EPISODES, "training episodes")
    eval_every: int = episodes_option(EVAL_EVERY, "training episodes between evaluations")
    eval_episodes: int = episodes_option(EVAL_EPISODES, "greedy evaluation episodes on the fixed evaluation seeds")
    seed: int = seed_option(0, "run seed: init, training episodes, sampling")
    noise: float = noise_option("observation noise level on the network input, in [0, 1]")
    gamma: float = option(0.9, "discount", low=0.0, high=1.0)
    tau: float = option(1.0, "GAE lambda", low=0.0, high=1.0)
    value_coef: float = option(0.5, "weight of the value loss", low=0.0, high=1e3, why="beyond, the policy loss "
                               "vanishes beside it")
    entropy_coef: float = option(0.0, "entropy bonus weight (reference: 0, none)", low=0.0, high=1e3,
                                 why="beyond, the policy loss vanishes beside it")
    max_grad_norm: float = option(250.0, "gradient-norm clip", above=0.0)
    lr: float = lr_option(1e-4, "Adam learning rate (actor-critic and, if any, the fine-tuned encoder)")
    action_selection: str = option("greedy", "greedy arg-max (reference) or sampling from the policy",
                                   choices=("greedy", "sample"))
    init: str = option("reference", "actor-critic init: Xavier on the actor/critic weights only (reference) "
                       "or on every weight with zero biases", choices=INITS)
    timeout_decisions: str = option("reference", "after a time-out, take the remaining decisions (reference) "
                                    "or stop deciding", choices=TIMEOUT_DECISIONS)
    phase_commands: str = option("reference", "reference: gripper -0.01 in the grasp phase and the wrist's yaw only "
                                 "from the grasp head in the grasp phase; ours: the cloning expert's -0.02 and the "
                                 "grasp head's yaw wherever it is chosen", choices=PHASE_COMMANDS)
    goal: str = goal_option()
    block_yaw: str = block_yaw_option()
    cross_env: bool = cross_env_option()
    fc2_gain: float = option(1.0, "diagnostic, bbrl only: the actor-critic reads fc2 times this (not a variant of "
                             "the paper)", low=1e-6, high=1e6)
    fc2_centre: bool = option(False, "diagnostic, bbrl only: the actor-critic reads fc2 minus the VAE file's fc2 "
                              "mean (needs --vae; not a variant of the paper)")

    def validate(self) -> None:
        """ConfigError naming the first field out of its bounds (see :mod:`introspect.options`)."""
        super().validate()
        if self.eval_every > self.episodes:
            raise ConfigError("eval_every", FieldName("eval_every"), f" ({self.eval_every}) is larger than ",
                              FieldName("episodes"), f" ({self.episodes})")
        if self.variant != "bbrl" and (self.fc2_gain != 1.0 or self.fc2_centre):
            field = "fc2_gain" if self.fc2_gain != 1.0 else "fc2_centre"
            raise ConfigError(field, FieldName(field), " is a diagnostic of the bbrl readout only (",
                              FieldName("variant"), f" {self.variant})")

    def evaluation_points(self) -> list[int]:
        """The training episodes after which the run evaluates: every ``eval_every`` and after the last."""
        return sorted(set(range(self.eval_every, self.episodes + 1, self.eval_every)) | {self.episodes})

    def uses_vae(self) -> bool:
        """Does this run read a VAE file (the encoder, or only its input statistics)?"""
        return self.variant in VAE_VARIANTS or self.fc2_centre


# A run's config.json: its config's fields, its inputs' provenance and MACHINE_KEY. Every run's states these
# fields (their defaults say nothing of a run):
RECORDED_FIELDS = ("variant", "seed", "noise", "episodes", "eval_every")
# A field added since is absent from an older run's config.json: that run used the field's default, or this.
BEFORE_FIELD = {"phase_commands": "ours"}  # runs from before the field existed used our phase commands


def read_run_config(run_dir: str | Path) -> ChoreographerConfig:
    """The config of the run in ``run_dir``, as its ``config.json`` states it (UsageError naming the file and
    the field that is missing, of the wrong type or out of bounds)."""
    values = read_config(run_dir)
    problem = scalar_problem(ChoreographerConfig, values, required=RECORDED_FIELDS)
    if problem is None:
        names = {f.name for f in fields(ChoreographerConfig)}
        config = ChoreographerConfig(**{**BEFORE_FIELD, **{k: v for k, v in values.items() if k in names}})
        try:
            config.validate()
            return config
        except ConfigError as exc:  # a field of the file, not a flag: a UsageError of its own
            problem = str(exc)
    raise UsageError(f"{Path(run_dir) / CONFIG_FILE}: {problem}")


MAX_INITS = 100_000  # one LSTM forward per initialisation, episode and decision point


@dataclass
class FEDiagnosticsConfig(Config):
    episodes: int = option(40, "expert episodes whose fc2 the diagnostics read (at least two: the greedy "
                           "variability is a spread over episodes)", low=2, high=100_000,
                           why="every step's 128 values are kept in memory")
    inits: int = option(300, "actor-critic initialisations of the greedy-variability metric", low=1,
                        high=MAX_INITS, why="one LSTM forward per initialisation, episode and decision point")
    init: str = option("reference", "actor-critic initialisation (as train-choreographer --init)", choices=INITS)
    fixed_order_episodes: int = option(200, "episodes of the fixed-order success (0 skips it)", low=0,
                                       high=100_000, why="an evaluation, not a training")
    sequence_episodes: int = option(0, "episodes per fixed behaviour sequence, 27 sequences (0 skips them)",
                                    low=0, high=10_000, why="27 sequences of that many episodes")
    phase_commands: str = option("reference", "phase commands of the sequences (as train-choreographer)",
                                 choices=PHASE_COMMANDS)
    seed: int = seed_option(123, "seed of the diagnostic episodes and of the initialisations")
