"""Which environment an episode runs in: its goals and its block's initial yaw (protocol §2).

``random`` / ``symmetric`` is Gymnasium's Fetch as the protocol describes it; ``fixed`` / ``one_sided`` is the
authors' lineage environment (the patched Fetch of ``cvas-ug/simple-reactive-nn``, which their BBRL code
needs). Every config that plays episodes declares the two fields with :func:`goal_option` and
:func:`block_yaw_option`, and every artifact records them: a stage built on one environment is refused on the
other (:func:`env_mismatch`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from introspect.errors import UsageError
from introspect.options import option

GOALS = ("random", "fixed")  # Gymnasium's goals drawn around the gripper; the lineage env's one goal
BLOCK_YAWS = ("symmetric", "one_sided")  # U(-0.3, 0.3); the lineage env's 2 atan(U(0, 0.15)), in [0, 0.30]


def goal_option() -> Any:
    return option("random", "goals: drawn around the gripper, half in the air (Gymnasium) or one goal 25 cm "
                  "above the table for every episode (the authors' lineage environment)", choices=GOALS)


def block_yaw_option() -> Any:
    return option("symmetric", "the block's initial yaw: uniform in [-0.3, 0.3] rad, or in [0, 0.30] as the "
                  "lineage environment draws it", choices=BLOCK_YAWS)


class HasEnvFields(Protocol):
    @property
    def goal(self) -> str: ...

    @property
    def block_yaw(self) -> str: ...


@dataclass(frozen=True)
class EnvOptions:
    """The environment's two options; the default is Gymnasium's."""

    goal: str = "random"
    block_yaw: str = "symmetric"

    def __post_init__(self) -> None:
        if self.goal not in GOALS:
            raise ValueError(f"unknown goal {self.goal!r}; choose from {', '.join(GOALS)}")
        if self.block_yaw not in BLOCK_YAWS:
            raise ValueError(f"unknown block yaw {self.block_yaw!r}; choose from {', '.join(BLOCK_YAWS)}")

    @classmethod
    def of(cls, config: HasEnvFields) -> EnvOptions:
        """The options a config's ``goal`` and ``block_yaw`` fields name."""
        return cls(config.goal, config.block_yaw)

    def describe(self) -> str:
        """``goal random, block yaw symmetric``: how an error line or a report names the environment."""
        return f"goal {self.goal}, block yaw {self.block_yaw}"


GYMNASIUM = EnvOptions()
LINEAGE = EnvOptions("fixed", "one_sided")


def env_mismatch(what: str, made_on: EnvOptions, used_on: EnvOptions) -> str | None:
    """One line naming the difference if ``what`` (made on ``made_on``) is used on another environment."""
    if made_on == used_on:
        return None
    return (f"{what}: made on another environment ({made_on.describe()}) than this one "
            f"({used_on.describe()}): pass --goal {made_on.goal} --block-yaw {made_on.block_yaw}")


def check_behaviours_env(made_on: EnvOptions, used_on: EnvOptions, cross_env: bool) -> None:
    """UsageError (exit 2, one line) if behaviours cloned on ``made_on`` are played on ``used_on``, unless
    ``cross_env``: the diagnostic that asks for exactly that."""
    problem = None if cross_env else env_mismatch("behaviours", made_on, used_on)
    if problem is not None:
        raise UsageError(problem + " (or --cross-env, to play them there on purpose)")


def check_vae_env(vae: str, made_on: EnvOptions, used_on: EnvOptions) -> None:
    """UsageError (exit 2, one line) if the VAE ``vae``, recorded on ``made_on``, is read on ``used_on``: an
    internal state is the VAE's reading of its own environment, so there is no crossing."""
    problem = env_mismatch(f"VAE {vae}", made_on, used_on)
    if problem is not None:
        raise UsageError(problem)


def cross_env_option() -> Any:
    return option(False, "diagnostic: play behaviours cloned on another environment than --goal / --block-yaw "
                  "name (refused otherwise)")
