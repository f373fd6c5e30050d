"""The one exception type for user mistakes.

A :class:`UserError` is something the user can fix (a wrong path, a bad value, a file whose
contents do not match what it claims). The CLI prints its message as one line and exits
with status 2, without a traceback. Everything else is a bug and keeps its traceback.
"""


class UserError(Exception):
    """A mistake in the user's input; the message names the file, field or row."""

    exit_code = 2
