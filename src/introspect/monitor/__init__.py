"""The monitor stage (after the choreographer): does the robot's internal state tell that an episode is
going wrong, or that its senses are noisy? Episodes are played with every step's internal state recorded
(:mod:`.play`), the VAE's reading of any network's activations is one function
(:func:`.trace.internal_state_trace`), and one classifier, cross-validated by episode, predicts the
outcome, the noise level and the phase (:mod:`.predict`, :mod:`.tasks`)."""

from introspect.monitor.records import InternalStateTrace, MonitorProvenance, MonitorRecord
from introspect.monitor.trace import internal_state_trace

__all__ = ["InternalStateTrace", "MonitorProvenance", "MonitorRecord", "internal_state_trace"]
