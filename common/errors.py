"""User-facing errors.

Every problem caused by the user's input (a bad flag, a wrong file, a config
of another run) raises :class:`UserError` with a one-line message that names
the problem and the fix. The CLI prints it and exits with status 2; library
callers get an ordinary exception (a ``ValueError`` subclass).
"""


class UserError(ValueError):
    """Bad input: the message names the problem and how to fix it."""
