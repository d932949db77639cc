"""The one error type the CLI turns into exit status 2 and a single stderr line."""


class UsageError(Exception):
    """Bad input from the user: an argument, a path, a file's contents. Nothing has been written."""


class NumericalFault(RuntimeError):
    """A NaN or inf in a loss or in weights: the run stops; a diagnostic is saved beside its outputs."""
