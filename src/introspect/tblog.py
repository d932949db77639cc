"""Optional TensorBoard curves next to the CSVs (which stay the source of truth).

With the ``[tensorboard]`` extra installed (``pip install 'introspect[tensorboard]'``),
:class:`TensorBoardLog` writes event files through ``torch.utils.tensorboard``; without
it every method is a no-op, so callers never test for it::

    tb = TensorBoardLog(out / "tb", purge_step=start)  # purge_step: a resumed run hides its replayed steps
    tb.scalar("train/success", 1.0, episode)
    tb.close()
    print(tb.hint())  # once: how to open the curves

The choreographer's tags: train/success, train/reward, value/approach, value/grasp,
value/retract, loss/policy, loss/value, eval/success.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, SupportsFloat

if TYPE_CHECKING:  # for the annotations only: tensorboard is an optional extra
    from torch.utils.tensorboard import SummaryWriter

HINT = "TensorBoard curves: tensorboard --logdir {logdir}"
INSTALL_HINT = "for TensorBoard curves: pip install 'introspect[tensorboard]'"

CHOREOGRAPHER_TAGS = ("train/success", "train/reward", "value/approach", "value/grasp", "value/retract",
                      "loss/policy", "loss/value", "eval/success")


def _summary_writer() -> type[SummaryWriter] | None:
    """torch's SummaryWriter class, or None when tensorboard is not installed."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # torch.utils.tensorboard raises ImportError without the tensorboard package
        return None
    return SummaryWriter


class TensorBoardLog:
    """Scalars into TensorBoard event files in ``log_dir``, or nothing if TensorBoard is absent.

    ``enabled=False`` makes it a no-op on purpose. ``purge_step``: when a killed run resumes
    from step T, TensorBoard hides the earlier attempt's events at steps >= T (no doubled curves).
    The folder is created on the first write only if TensorBoard is available.
    """

    def __init__(self, log_dir: str | Path, enabled: bool = True, purge_step: int | None = None,
                 flush_secs: int = 30) -> None:
        self.log_dir = Path(log_dir)
        self._writer: SummaryWriter | None = None
        if enabled:
            writer_cls = _summary_writer()
            if writer_cls is not None:
                self._writer = writer_cls(log_dir=str(self.log_dir), purge_step=purge_step, flush_secs=flush_secs)

    @property
    def available(self) -> bool:
        """True if scalars are being written (TensorBoard installed, enabled, not closed)."""
        return self._writer is not None

    def scalar(self, tag: str, value: SupportsFloat | None, step: int) -> None:
        """One point of curve ``tag``; ``value`` None (e.g. a value that was not computed) is skipped."""
        if self._writer is None or value is None:
            return
        value = float(value)  # also a 0-d tensor or numpy scalar
        if math.isnan(value):
            return
        self._writer.add_scalar(tag, value, int(step))

    def scalars(self, values: Mapping[str, SupportsFloat | None], step: int) -> None:
        """Several curves at one step: ``{tag: value}``."""
        for tag, value in values.items():
            self.scalar(tag, value, step)

    def flush(self) -> None:
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def hint(self) -> str:
        """How to open the curves, or how to get them."""
        return HINT.format(logdir=self.log_dir) if self._writer is not None else INSTALL_HINT

    def __enter__(self) -> TensorBoardLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
