"""The hand-coded expert: the protocol §3 table, as a driver of the episode runner."""

from __future__ import annotations

import numpy as np

from introspect.env.runner import GRASP, DriverBase, phase_target

XYZ_GAIN = 6.0  # xyz command = 6 * target vector
YAW_GAIN = 5.0  # dyaw = clip(5 * relative yaw): ~0.5 of the error per step at 0.1 rad/step
REL_YAW = 25  # index of the relative-yaw entry in the observation


def expert_command(phase: int, obs: np.ndarray, goal: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``[dx, dy, dz, dyaw]`` of the expert in ``phase``, clipped to the action range."""
    out = np.empty(4, dtype=np.float32) if out is None else out
    out[:3] = np.clip(XYZ_GAIN * phase_target(phase, obs, goal), -1.0, 1.0)
    out[3] = np.clip(YAW_GAIN * obs[REL_YAW], -1.0, 1.0) if phase == GRASP else 0.0
    return out


class ExpertDriver(DriverBase):
    """Drives every phase with the hand-coded expert (uses the true state only)."""

    def __init__(self) -> None:
        self._out = np.empty(4, dtype=np.float32)

    def command(self, phase: int, net_input: np.ndarray, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return expert_command(phase, obs, goal, self._out)
