"""Errors the command line reports as one line."""


class UserError(Exception):
    """A mistake in the user's input (file, field, option): exit code 2, no traceback."""


class RunIncomplete(Exception):
    """A run that stopped before its stop time (divergence, FMU error): exit code 1."""
