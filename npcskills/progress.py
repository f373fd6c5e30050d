"""Progress on stderr: a tqdm bar on a terminal, one line per phase anywhere else.

A bar redirected to a file or a pipe writes every refresh (carriage returns, tens of kB
for a demo run), so the commands draw it only when stderr is a terminal.
"""

from __future__ import annotations

import sys


def stderr_is_terminal() -> bool:
    """True when stderr is a terminal (draw a bar); false for a file, a pipe or a capture."""
    isatty = getattr(sys.stderr, "isatty", None)
    try:
        return bool(isatty is not None and isatty())
    except ValueError:  # a closed stream
        return False
