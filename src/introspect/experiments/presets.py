"""Presets are data: the sizes of every stage of ``introspect reproduce`` (protocol §8)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from introspect.choreographer import VARIANTS
from introspect.env.options import GYMNASIUM, EnvOptions, block_yaw_option, goal_option
from introspect.errors import UsageError
from introspect.introspection.config import MAX_EPOCHS, MAX_POINTS, MAX_RECORDED_EPISODES, RECORDING_DRIVERS
from introspect.monitor.config import MAX_MONITOR_EPISODES, PredictConfig
from introspect.options import Config, ConfigError, FieldName, config_from_json, episodes_option, option
from introspect.protocol import (
    CLONING_EPISODES,
    EVAL_EPISODES,
    EVAL_EVERY,
    EXP3_NOISE,
    RECORDED_EPISODES,
    TRAINING_EPISODES,
    VAE_EPOCHS,
)

MAX_SEEDS = 1000  # seeds per variant: one run each
SEEDS_WHY = "one run per seed and variant"
RECORDED_WHY = "the recording is held in memory"
EPOCHS_WHY = "the VAE's training time grows with them"
MAX_FE_DRAWS = 50
FE_DRAWS_WHY = "each draw is a whole sweep of behaviours, VAEs and runs"


_POINTS_WHY = "the t-SNE of more points would take hours"
EXP4_MIN_EPISODES = 2 * PredictConfig().folds  # the prediction's folds hold whole episodes, at least two each


@dataclass(frozen=True)
class Preset(Config):
    """The sizes of every stage of a sweep; a field left out keeps the paper's protocol. Each field declares
    its bounds once (:mod:`introspect.options`), as every config does."""

    name: str = option("custom", "the preset's name: the report's, and the default sweep folder's")
    train_behaviours: bool = option(False, "train the behaviours (False: use the ones shipped in the package, "
                                    "noise-free, as trained)")
    behaviour_episodes: tuple[int, int, int] = episodes_option(CLONING_EPISODES, "cloning stages, noise-free "
                                                               "(when trained)")
    activation_episodes: int = episodes_option(RECORDED_EPISODES, "episodes recorded for each noise level's VAE "
                                               "dataset", high=MAX_RECORDED_EPISODES, why=RECORDED_WHY)
    activation_driver: str = option("behaviours", "who drives them: behaviours (reference code) | expert (paper "
                                    "text)", choices=RECORDING_DRIVERS, label="recording driver")
    vae_epochs: int = option(VAE_EPOCHS, "VAE training epochs", low=1, high=MAX_EPOCHS, why=EPOCHS_WHY)
    exp2_seeds: int = option(10, "experiment 2: seeds per variant", low=1, high=MAX_SEEDS, why=SEEDS_WHY)
    exp2_variants: tuple[str, ...] = option(VARIANTS, "experiment 2: variants", choices=VARIANTS, label="variant")
    exp3_seeds: int = option(5, "experiment 3: seeds per variant and noise level (0: skip)", low=0, high=MAX_SEEDS,
                             why=SEEDS_WHY)
    exp3_noise: tuple[float, ...] = option(EXP3_NOISE, "experiment 3: noise levels", low=0.0, high=1.0)
    exp3_variants: tuple[str, ...] = option(("bbrl", "means_fe", "means", "means_logvar"),
                                            "experiment 3: variants (the paper drops 2D)", choices=VARIANTS,
                                            label="variant")
    exp3_episodes: int | None = episodes_option(None, "experiment 3 training episodes (None: same as episodes)")
    episodes: int = episodes_option(TRAINING_EPISODES, "choreographer training episodes")
    eval_every: int = episodes_option(EVAL_EVERY, "episodes between evaluations")
    eval_episodes: int = episodes_option(EVAL_EPISODES, "episodes per evaluation")
    tsne_points: int = option(3000, "points embedded in the t-SNE figure", low=10, high=MAX_POINTS, why=_POINTS_WHY)
    video: bool = option(True, "render a GIF of the best variant into the report")
    exp4_episodes: int = option(200, "experiment 4 (ours, not in the paper): monitored episodes per controller "
                                "(the fixed order, experiment 2's seed-0 run, one trained for a tenth of the episodes) "
                                "and noise level "
                                "(0: skip)", low=0, high=MAX_MONITOR_EPISODES,
                                why="each record is held in memory, ~50 kB an episode")
    goal: str = goal_option()
    block_yaw: str = block_yaw_option()
    fe_draws: int = option(1, "feature networks the sweep replicates over: draw d clones the behaviours with seed "
                           "d and has its own VAEs and runs; the statistics pool them and the report shows each "
                           "(more than 1 needs train_behaviours)", low=1, high=MAX_FE_DRAWS, why=FE_DRAWS_WHY)

    def noise_levels(self) -> tuple[float, ...]:
        """The noise levels the sweep trains a VAE for.

        Returns:
            0, then experiment 3's levels when it runs.
        """
        return (0.0,) + (self.exp3_noise if self.exp3_seeds > 0 else ())

    def with_overrides(self, **kw: Any) -> Preset:  # Any: a value of any field, which validate() checks
        """This preset with some fields replaced (a UsageError for an unknown field or a bad size).

        Args:
            **kw: preset fields and their values; a value of None keeps the field as it is.

        Returns:
            The new, validated preset.
        """
        known = {f.name for f in fields(self)}
        bad = [k for k in kw if k not in known]
        if bad:
            raise UsageError(f"unknown preset field(s): {', '.join(bad)}")
        p = replace(self, **{k: v for k, v in kw.items() if v is not None})
        p.validate()
        return p

    def validate(self) -> None:
        """Refuse (UsageError, "preset field ...") a field out of its declared bounds or choices, an evaluation
        interval longer than the training, an experiment 2 without ``bbrl``, and more than one FE draw of the
        shipped behaviours. A preset's fields are not
        ``reproduce``'s flags, so the error names the field."""
        try:
            super().validate()
            if self.eval_every > min(self.episodes, self.exp3_episodes or self.episodes):
                raise ConfigError("eval_every", FieldName("eval_every"), f" ({self.eval_every}) is larger than the "
                                  "training episodes")
            if "bbrl" not in self.exp2_variants:
                raise ConfigError("exp2_variants", FieldName("exp2_variants"), " needs the bbrl baseline")
            if 0 < self.exp4_episodes < EXP4_MIN_EPISODES:
                raise ConfigError("exp4_episodes", FieldName("exp4_episodes"), f" {self.exp4_episodes} is fewer "
                                  f"than {EXP4_MIN_EPISODES} (the prediction's {PredictConfig().folds} folds hold "
                                  "whole episodes); 0 skips experiment 4")
            if EnvOptions.of(self) != GYMNASIUM and not self.train_behaviours:
                raise ConfigError("goal", FieldName("goal"), f" {self.goal} / ", FieldName("block_yaw"),
                                  f" {self.block_yaw} needs ", FieldName("train_behaviours"),
                                  " (the shipped behaviours were cloned on Gymnasium's environment)")
            if self.fe_draws > 1 and not self.train_behaviours:
                raise ConfigError("fe_draws", FieldName("fe_draws"), f" {self.fe_draws} needs ",
                                  FieldName("train_behaviours"), " (the shipped behaviours are one draw)")
        except ConfigError as exc:
            raise UsageError(f"preset field {exc.text()}") from None


PRESET_FILE = "preset.json"  # a sweep folder's record of its preset (and overrides)
# Fields added since sweeps were first made, with the value a sweep folder's preset.json that lacks one was
# made with: one feature-network draw, no experiment 4.
EARLIER_VALUES: dict[str, Any] = {"fe_draws": 1, "exp4_episodes": 0, "goal": "random", "block_yaw": "symmetric"}


def with_earlier_values(recorded: dict[str, Any]) -> dict[str, Any]:
    """A sweep folder's ``preset.json`` with the fields it predates (:data:`EARLIER_VALUES`) filled in."""
    return {**EARLIER_VALUES, **recorded}


def preset_from_dict(d: Any, where: str = PRESET_FILE, recorded: bool = False) -> Preset:
    """A :class:`Preset` from its JSON (a user's preset file, or with ``recorded`` a sweep folder's
    ``preset.json``, whose missing fields hold what it was made with), every field's type and bounds checked
    (UsageError naming ``where`` and the field)."""
    if not isinstance(d, dict):
        raise UsageError(f"{where} holds a JSON {type(d).__name__}, not a preset")
    if recorded:
        d = with_earlier_values(d)
    try:
        return config_from_json(Preset, d, required=("name",))
    except ConfigError as exc:  # a field of the wrong type
        raise UsageError(f"{where}: preset field {exc.text()}") from None
    except UsageError as exc:  # an unknown or missing field, or one out of bounds (Preset.validate)
        raise UsageError(f"{where}: {exc}") from None


PRESETS: dict[str, Preset] = {
    # Everything end to end, tiny: CI runs it. Numbers mean nothing at this size. The expert drives the
    # recording: behaviours cloned for 4 episodes never finish approach, so they would record one behaviour.
    "smoke": Preset(
        name="smoke", train_behaviours=True, behaviour_episodes=(4, 4, 4), activation_episodes=8,
        activation_driver="expert", vae_epochs=3,
        exp2_seeds=1, exp3_seeds=1, exp3_noise=(0.05,), episodes=12, eval_every=6, eval_episodes=2,
        tsne_points=200, video=True, exp4_episodes=10,
    ),
    # The paper's protocol at fewer seeds: shipped behaviours; experiments 2 and 3 at the paper's 2 000
    # episodes per run (3 seeds x 6 variants, the scaling control included; 2 seeds x 4 variants x 2 noise
    # levels), evaluation of 10 episodes every 100; 300 recorded episodes and a 50-epoch VAE per noise
    # level (the reference's file is its 46-epoch state); experiment 4 at 200 monitored episodes per record.
    # Fewer seeds than the paper widen every CI. `--plan` projects its wall time on this machine; measured
    # times are in docs/measurements.md.
    "quick": Preset(
        name="quick", train_behaviours=False, activation_episodes=300, vae_epochs=50, exp2_seeds=3,
        exp3_seeds=2, episodes=2000, eval_every=100, eval_episodes=10, tsne_points=2000,
    ),
    # protocol §7 in full: behaviours trained from scratch (once, noise-free; the reference's schedule, 2 500 /
    # 2 000 / 3 000, which with its per-dimension retract steps reaches 0.985 in the fixed order: README),
    # 10 seeds (exp. 2), 5 seeds x 2 noise levels (exp. 3).
    "paper": Preset(name="paper", train_behaviours=True),
}
"""The presets by name, smallest first: ``introspect reproduce --preset NAME``."""
