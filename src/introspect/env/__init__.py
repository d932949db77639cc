"""Stage 1: the wrist-yaw Fetch environment, the hand-coded expert and the episode runner."""

from __future__ import annotations

ENV_ID = "introspect/FetchPickAndPlaceRot-v0"
PHASES = ("approach", "grasp", "retract", "hold")  # an episode's phases, in order (protocol §3)
BEHAVIOURS = PHASES[:3]  # the phases a behaviour drives; the choreographer decides at each one's start


def register_envs() -> None:
    """Register ``introspect/FetchPickAndPlaceRot-v0`` with Gymnasium (idempotent)."""
    import gymnasium as gym

    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="introspect.env.fetch_rot:FetchPickAndPlaceRotEnv",
            max_episode_steps=50,
        )
