"""The ``introspect`` console script: Ctrl-C is handled from the first line, before any heavy import.

Importing the CLI loads the package (gymnasium, MuJoCo) and, for most commands, torch: seconds on a
loaded machine. A signal in that window would otherwise be a traceback, or, caught in some
library's cleanup, lost. Here it is only recorded while the imports run; then the CLI exits 130
(143 for SIGTERM) with one line before doing any work. A top-level module, so that importing it
does not import the package first.

The handlers are installed when this module is imported, not when ``main`` is called: the wrapper
pip writes runs a line of its own between the two (``sys.argv[0] = ...``), and a signal there would
be a traceback. Only the console script imports this module.
"""

# _signal, not signal: the C module is there at once, signal builds its enums first (a window of its own)
import _signal as signal  # type: ignore[import-not-found]  # typeshed has stubs for signal only
import sys

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_received: list[int] = []


def _defer(signum: int, _frame: object) -> None:  # object: unused; FrameType needs an import
    _received.append(signum)


def _hold() -> dict[int, object]:
    old = {}
    for sig in _SIGNALS:
        try:
            if signal.getsignal(sig) is not signal.SIG_IGN:  # started with it ignored: keep it ignored
                old[sig] = signal.signal(sig, _defer)
        except (ValueError, OSError):
            pass
    return old


_held = _hold()


def main() -> int:
    received = _received

    def stopped() -> int:
        what = "terminated" if received and received[0] == signal.SIGTERM else "interrupted"
        sys.stderr.write(f"introspect: {what}: nothing was done\n")
        return 128 + (received[0] if received else signal.SIGINT)

    try:
        from introspect import cli
        from introspect import signals as policy
    except BaseException:  # an import that failed because of the signal is the signal's doing
        if not received:
            raise
        return stopped()
    if received:
        return stopped()
    policy.PENDING = received  # cli.main replaces these handlers; anything received until then counts
    try:
        return cli.main()
    finally:  # the command has ended (and said so): a signal now only races the exit, and is ignored
        for sig in _held:
            try:
                signal.signal(sig, signal.SIG_IGN)
            except (ValueError, OSError, TypeError):
                pass


if __name__ == "__main__":
    raise SystemExit(main())
