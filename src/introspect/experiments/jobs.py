"""The experiments stage's entry points, called by the CLI: the sweep, the report, a video, the bench.

(The sweep's own jobs call the earlier stages' ``jobs`` modules.)
"""

from introspect.experiments.bench import BenchConfig, format_bench, run_bench
from introspect.experiments.pipeline import SweepConfig, reproduce
from introspect.experiments.pipeline import build as report
from introspect.experiments.render import RenderConfig, render_episode

__all__ = ["BenchConfig", "RenderConfig", "SweepConfig", "format_bench", "render_episode", "report", "reproduce",
           "run_bench"]
