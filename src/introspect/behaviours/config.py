"""The behaviours stage's configs (protocol §4): torch-free, so that ``--help`` reads them at once."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar

from introspect.env.config import LOCKSTEP_LANES, EvaluationConfig
from introspect.env.options import block_yaw_option, cross_env_option, goal_option
from introspect.options import (
    EPISODES_WHY,
    MAX_EPISODES,
    Config,
    ConfigError,
    FieldName,
    lr_option,
    noise_option,
    option,
    seed_option,
)
from introspect.protocol import CLONING_EPISODES

# How the FE's Linear weights start (protocol §4): Xavier-normal (reference, ``bbrl/models/feature_net.py``)
# or PyTorch's default (the baseline study's older behaviours, docs/baseline/behaviours-default-init). Biases
# and heads keep PyTorch's default.
FE_INITS = ("xavier_normal", "pytorch")
# What the FE reads in the approach phase (protocol §4, reference): the true observation, or one whose relative z
# (``obs[8]``) carries the approach's +0.03 hover offset, as the reference edits it in place before the
# network sees it. It is a property of the trained behaviours, so it travels in their state dict.
APPROACH_INPUTS = {"true": 0.0, "hover": 0.03}
TARGETS = ("unclipped", "clipped")
RETRACT_STEPS = ("per_dimension", "joint")
GRASP_GRIPPERS = ("ours", "reference")


@dataclass
class CloningConfig(Config):
    """Staged behaviour cloning: the options of ``introspect train-behaviours``, one field each."""

    # fields added since cloning runs were first recorded, and the value every earlier one had
    EARLIER_VALUES: ClassVar[dict[str, Any]] = {"goal": "random", "block_yaw": "symmetric", "grasp_gripper": "ours"}

    episodes: tuple[int, int, int] = option(
        CLONING_EPISODES, "episodes of the approach, grasp and retract stages (reference schedule); with "
        "--init a 0 skips that stage", low=0, high=MAX_EPISODES, why=EPISODES_WHY, metavar=("A", "G", "R"))
    lr: float = lr_option(1e-4)
    noise: float = noise_option("observation noise on the learner's input, in [0, 1] (not part of the paper's "
                                "protocol: the reference clones noise-free and experiment 3 uses those behaviours)")
    seed: int = seed_option(0, "run seed: init, episodes, sampling")
    checkpoint_every: int = option(250, "episodes between resumable checkpoints", low=1, high=10**9)
    init: str | None = option(None, "continue from these trained behaviours (a folder or .pt) instead of a fresh "
                              "network")
    fe_init: str = option("xavier_normal", "a fresh network's FE weights: Xavier-normal (reference) or PyTorch's "
                          "default (with --targets clipped --retract-steps joint: how the baseline study's older "
                          "behaviours were cloned)", choices=FE_INITS)
    targets: str = option("unclipped", "xyz targets: the unclipped 6*t (reference, every stage) or the expert's "
                          "command clipped to [-1, 1]", choices=TARGETS)
    approach_input: str = option("true", "what the FE reads in the approach phase: the true observation, or one "
                                 "whose relative z carries the +0.03 hover offset (reference); stored with the "
                                 "behaviours, every later stage feeds them the same", choices=tuple(APPROACH_INPUTS))
    goal: str = goal_option()
    block_yaw: str = block_yaw_option()
    retract_steps: str = option("per_dimension", "retract stage: one Adam step per action dimension, three per env "
                                "step (reference), or one step on the summed loss", choices=RETRACT_STEPS)
    grasp_gripper: str = option("ours", "the grasp phase's gripper command: the expert's -0.02 in every stage, or "
                                "the reference's: -0.02 in the approach stage's episodes, -0.01 in the grasp and "
                                "retract stages'", choices=GRASP_GRIPPERS)

    def __post_init__(self) -> None:
        if self.init is not None:  # one spelling of a path: part of the run's identity
            self.init = str(Path(self.init))

    def validate(self) -> None:
        """ConfigError naming the first field out of its bounds (see :mod:`introspect.options`)."""
        super().validate()
        if self.init is not None and not Path(self.init).exists():
            raise ConfigError("init", f"not found: {self.init}")
        low = 0 if self.init else 1  # continuing from --init may skip stages
        if len(self.episodes) != 3 or any(int(e) < low for e in self.episodes) or sum(self.episodes) == 0:
            what = "non-negative" if self.init else "positive"
            raise ConfigError("episodes", FieldName("episodes"),
                              f" needs three {what} counts (approach grasp retract), "
                              f"got {self.episodes}")

    def identity(self) -> dict[str, Any]:
        """What must match for a directory to be resumed (checkpoint cadence may differ)."""
        d = asdict(self)
        d.pop("checkpoint_every")
        d["episodes"] = list(self.episodes)
        return d


@dataclass
class BehaviourEvaluationConfig(EvaluationConfig):
    """The learned heads in the fixed order: the options of ``introspect evaluate-behaviours``."""

    seed: int = seed_option(123, "evaluation seed")
    cross_env: bool = cross_env_option()
    sequential: bool = option(False, f"play the episodes one at a time (default: {LOCKSTEP_LANES} at a time in "
                              "lockstep, one batched forward per step; the two may differ in the last bits, "
                              "see docs/reproducibility.md)")
