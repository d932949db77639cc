"""The experiments' configs: a sweep (``reproduce``), a rendered episode (``render``) and the bench.
Torch-free, so that ``--help`` reads them at once."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from introspect.env.options import BLOCK_YAWS, GOALS
from introspect.experiments.presets import MAX_SEEDS, PRESETS, Preset, preset_from_dict
from introspect.loading import read_json
from introspect.options import (
    EPISODES_WHY,
    MAX_EPISODES,
    MAX_WORKERS,
    WORKERS_WHY,
    Config,
    episodes_option,
    option,
)

BACKENDS = ("local", "ray")  # where a sweep's jobs run (experiments.sweep.launchers)


@dataclass
class SweepConfig(Config):
    """A sweep: the options of ``introspect reproduce``, one field each (``overrides``: any other preset
    field, from Python only)."""

    preset: str = option("quick", "sizes of every stage", choices=tuple(PRESETS))
    preset_file: str | None = option(None, "a preset of your own, as JSON: the fields of a sweep folder's "
                                     "preset.json, each checked (instead of --preset)")
    workers: int | None = option(None, "parallel runs (default: number of cores)", low=1, high=MAX_WORKERS,
                                 why=WORKERS_WHY)
    backend: str = option("local", "local process pool or a Ray cluster", choices=BACKENDS)
    ray_address: str | None = option(None, "address of a running Ray cluster (default: start one here)")
    seeds: int | None = option(None, "override: experiment-2 seeds", low=1, high=MAX_SEEDS,
                               why="one run per seed and variant")
    episodes: int | None = episodes_option(None, "override: choreographer training episodes")
    eval_episodes: int | None = episodes_option(None, "override: episodes per evaluation")
    goal: str | None = option(None, "override: the environment's goals (default: the preset's)", choices=GOALS)
    block_yaw: str | None = option(None, "override: the block's initial yaw (default: the preset's)",
                                   choices=BLOCK_YAWS)
    overrides: dict[str, Any] = option(None, "any other preset field: {name: value}", cli=False, default_factory=dict)
    plan: bool = option(False, "print the job graph, the expected env steps per kind of job and a projected wall "
                        "time on --workers (a few seconds of calibration); runs nothing, writes nothing")
    rates: str | None = option(None, "with --plan: this machine's rates from an `introspect bench --json` output "
                               "instead of calibrating")

    def validate(self) -> None:
        """ConfigError naming the first field out of its bounds; then the preset with its overrides, checked as
        ``reproduce`` checks it (a UsageError naming an unknown or out-of-bounds override: here, not later)."""
        super().validate()
        if self.preset_file is None:  # a preset file is read, and checked, by settings() when the sweep starts
            self.settings()

    def settings(self) -> Preset:
        """The preset with this sweep's overrides (validated)."""
        base = preset_from_dict(read_json(self.preset_file, "preset file"), self.preset_file) if self.preset_file \
            else PRESETS[self.preset]
        return base.with_overrides(
            **{"exp2_seeds": self.seeds, "episodes": self.episodes, "eval_episodes": self.eval_episodes,
               "goal": self.goal, "block_yaw": self.block_yaw, **self.overrides})


@dataclass
class RenderConfig(Config):
    """Which episode to render: the options of ``introspect render``, one field each."""

    episode: int = option(0, "which evaluation episode", low=0, high=2**31 - 1, why="an episode index")
    size: tuple[int, int] = option((320, 240), "frame width and height in pixels", low=16, high=4096, cli=False)


@dataclass
class BenchConfig(Config):
    """What the bench measures: the options of ``introspect bench``, one field each."""

    episodes: int = episodes_option(40, "episodes per measurement")
    process_episodes: int = option(400, "training episodes of the whole-process measurement (0 skips it)", low=0,
                                   high=MAX_EPISODES, why=EPISODES_WHY)
    sweep: bool = option(True, "skip the sweep measurement", flag="--no-sweep")
    sweep_preset: str = option("smoke", "preset of the sweep measurement: a whole reproduce, its efficiency and "
                               "physics ratio", choices=tuple(PRESETS))
    sweep_workers: int = option(2, "workers of the sweep measurement", low=1, high=MAX_WORKERS, why=WORKERS_WHY)
