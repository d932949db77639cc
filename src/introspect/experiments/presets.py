"""Presets are data: the sizes of every stage of ``introspect reproduce`` (protocol §8)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from introspect.choreographer import VARIANTS
from introspect.errors import UsageError
from introspect.introspection.jobs import MAX_POINTS, MAX_RECORDED_EPISODES, RECORDING_DRIVERS
from introspect.introspection.vae import MAX_EPOCHS
from introspect.options import MAX_EPISODES
from introspect.protocol import (
    CLONING_EPISODES,
    EVAL_EPISODES,
    EVAL_EVERY,
    RECORDED_EPISODES,
    TRAINING_EPISODES,
    VAE_EPOCHS,
)

MAX_SEEDS = 1000  # seeds per variant: one run each


@dataclass(frozen=True)
class Preset:
    """The sizes of every stage of a sweep; a field left out keeps the paper's protocol."""

    name: str
    train_behaviours: bool = False  # False: use the behaviours shipped in the package (noise-free, as trained)
    behaviour_episodes: tuple[int, int, int] = CLONING_EPISODES  # cloning stages, noise-free (when trained)
    activation_episodes: int = RECORDED_EPISODES  # episodes recorded for each noise level's VAE dataset
    activation_driver: str = "behaviours"  # who drives them: behaviours (reference code) | expert (paper text)
    vae_epochs: int = VAE_EPOCHS  # VAE training epochs
    exp2_seeds: int = 10  # experiment 2: seeds per variant
    exp2_variants: tuple[str, ...] = VARIANTS  # experiment 2: variants
    exp3_seeds: int = 5  # experiment 3: seeds per variant and noise level (0: skip)
    exp3_noise: tuple[float, ...] = (0.05, 0.10)  # experiment 3: noise levels
    exp3_variants: tuple[str, ...] = ("bbrl", "means_fe", "means", "means_logvar")  # the paper drops 2D
    exp3_episodes: int | None = None  # experiment 3 training episodes (None: same as ``episodes``)
    episodes: int = TRAINING_EPISODES  # choreographer training episodes
    eval_every: int = EVAL_EVERY  # episodes between evaluations
    eval_episodes: int = EVAL_EPISODES  # episodes per evaluation
    tsne_points: int = 3000  # points embedded in the t-SNE figure
    video: bool = True  # render a GIF of the best variant into the report

    def noise_levels(self) -> tuple[float, ...]:
        """The noise levels the sweep trains a VAE for.

        Returns:
            0, then experiment 3's levels when it runs.
        """
        return (0.0,) + (self.exp3_noise if self.exp3_seeds > 0 else ())

    def with_overrides(self, **kw) -> Preset:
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
        """Refuse (UsageError) sizes that are not positive or above a stage's limit, an evaluation interval
        longer than the training, an unknown variant or driver, and an experiment 2 without ``bbrl``."""
        for name in ("activation_episodes", "vae_epochs", "exp2_seeds", "episodes", "eval_every", "eval_episodes",
                     "tsne_points"):
            if getattr(self, name) <= 0:
                raise UsageError(f"preset field {name} must be positive, got {getattr(self, name)}")
        for name, limit in self._limits().items():  # the stages' own limits: a preset.json cannot exhaust memory
            values = getattr(self, name)
            for v in values if isinstance(values, tuple) else (values,):
                if v is not None and v > limit:
                    raise UsageError(f"preset field {name} {v} is more than the limit {limit}")
        if self.exp3_seeds < 0:
            raise UsageError(f"preset field exp3_seeds must be 0 or positive, got {self.exp3_seeds}")
        if self.tsne_points < 10:
            raise UsageError(f"preset field tsne_points must be at least 10, got {self.tsne_points}")
        if self.eval_every > min(self.episodes, self.exp3_episodes or self.episodes):
            raise UsageError(f"eval_every ({self.eval_every}) is larger than the training episodes")

        if self.activation_driver not in RECORDING_DRIVERS:
            raise UsageError(f"preset field activation_driver must be one of {', '.join(RECORDING_DRIVERS)}, "
                             f"got {self.activation_driver!r}")
        for v in (*self.exp2_variants, *self.exp3_variants):
            if v not in VARIANTS:
                raise UsageError(f"unknown variant {v!r} in preset {self.name}")
        if "bbrl" not in self.exp2_variants:
            raise UsageError("experiment 2 needs the bbrl baseline")

    @staticmethod
    def _limits() -> dict[str, int]:
        return {"behaviour_episodes": MAX_EPISODES, "activation_episodes": MAX_RECORDED_EPISODES,
                "vae_epochs": MAX_EPOCHS, "exp2_seeds": MAX_SEEDS, "exp3_seeds": MAX_SEEDS, "episodes": MAX_EPISODES,
                "exp3_episodes": MAX_EPISODES, "eval_every": MAX_EPISODES, "eval_episodes": MAX_EPISODES,
                "tsne_points": MAX_POINTS}


def _field_ok(name: str, value, default) -> bool:
    """Does ``value`` (from JSON) have the type of the preset field whose default is ``default``?"""
    if name == "exp3_episodes":
        return value is None or (type(value) is int and value > 0)
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int):
        return type(value) is int
    if isinstance(default, str):
        return isinstance(value, str)
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            return False
        if name == "behaviour_episodes":
            return len(value) == 3 and all(type(v) is int and v > 0 for v in value)
        if name == "exp3_noise":
            return all(type(v) in (int, float) and 0.0 <= v <= 1.0 for v in value)
        return all(isinstance(v, str) for v in value)
    return True


PRESET_FILE = "preset.json"  # a sweep folder's record of its preset (and overrides)


def preset_from_dict(d, where: str = PRESET_FILE) -> Preset:
    """A :class:`Preset` from its JSON (``preset.json``), every field's type and value checked."""
    if not isinstance(d, dict):
        raise UsageError(f"{where} holds a JSON {type(d).__name__}, not a preset")
    known = {f.name: f for f in fields(Preset)}
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise UsageError(f"{where}: unknown preset field(s) {', '.join(unknown)}")
    if not isinstance(d.get("name"), str):
        raise UsageError(f"{where}: the preset has no name")
    defaults = {n: f.default for n, f in known.items() if n != "name"}
    for name, value in d.items():
        if name != "name" and not _field_ok(name, value, defaults[name]):
            raise UsageError(f"{where}: preset field {name} has an invalid value {value!r}")
    values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    p = Preset(**values)
    try:
        p.validate()
    except UsageError as exc:
        raise UsageError(f"{where}: {exc}") from None
    return p


PRESETS: dict[str, Preset] = {
    # Everything end to end, tiny: CI runs it. Numbers mean nothing at this size. The expert drives the
    # recording: behaviours cloned for 4 episodes never finish approach, so they would record one behaviour.
    "smoke": Preset(
        name="smoke", train_behaviours=True, behaviour_episodes=(4, 4, 4), activation_episodes=8,
        activation_driver="expert", vae_epochs=3,
        exp2_seeds=1, exp3_seeds=1, exp3_noise=(0.05,), episodes=12, eval_every=6, eval_episodes=2,
        tsne_points=200, video=True,
    ),
    # The paper's protocol at fewer seeds: shipped behaviours; experiments 2 and 3 at the paper's 2 000
    # episodes per run (3 seeds x 6 variants, the scaling control included; 2 seeds x 4 variants x 2 noise
    # levels), evaluation of 10 episodes every 100; 300 recorded episodes and a 50-epoch VAE per noise
    # level (the reference's file is its 46-epoch state). Fewer seeds than the paper widen every CI;
    # sized so a quiet 2-core run of this AMD EPYC (raw physics ~700-800 env steps/s per core) ends in <= 55 min.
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
