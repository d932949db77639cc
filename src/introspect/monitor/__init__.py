"""The monitor stage (after the choreographer): does the robot's internal state tell that an episode is
going wrong, or that its senses are noisy? Episodes are played with every step's internal state recorded
(:mod:`.play`), the VAE's reading of any network's activations is one function
(:func:`.trace.internal_state_trace`), and one classifier, cross-validated by episode, predicts the
outcome, the noise level and the phase (:mod:`.predict`, :mod:`.tasks`).

The stage's public names load on first use (PEP 562), as the introspection stage's do: importing its
configs (:mod:`.config`) does not load torch through this package.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from introspect.lazy import lazy_exports

if TYPE_CHECKING:  # the same names, eagerly, for type checkers and editors
    from introspect.monitor.records import InternalStateTrace, MonitorProvenance, MonitorRecord
    from introspect.monitor.trace import internal_state_trace

_HOME = {  # public name -> the module that defines it
    "InternalStateTrace": "introspect.monitor.records",
    "MonitorProvenance": "introspect.monitor.records",
    "MonitorRecord": "introspect.monitor.records",
    "internal_state_trace": "introspect.monitor.trace",
}

__all__ = ["InternalStateTrace", "MonitorProvenance", "MonitorRecord", "internal_state_trace"]

__getattr__, __dir__ = lazy_exports(__name__, _HOME, __all__)
