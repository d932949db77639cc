"""The choreographer's reward (protocol §5): one number per decision.

The approach and grasp decisions are rewarded by whether their phase finished before its step limit;
the retract decision by whether the episode succeeded. The reference uses ±1 for both.
"""

from __future__ import annotations

PHASE_COMPLETED = 1.0  # the approach or grasp phase finished before its step limit
PHASE_TIMED_OUT = -1.0  # ... or ran out of steps (and every later phase's decision earns this too)
SUCCESS = 1.0  # the block ended at the goal: the retract decision's reward
FAILURE = -1.0


def phase_reward(completed: bool) -> float:
    """The reward of an approach or grasp decision."""
    return PHASE_COMPLETED if completed else PHASE_TIMED_OUT


def outcome_reward(success: bool) -> float:
    """The reward of the retract decision: the episode's outcome."""
    return SUCCESS if success else FAILURE
