"""The exceptions the command line turns into an exit status, each carrying its own.

- :class:`UserError`: something the user can fix (a wrong path, a bad value, a file whose
  contents do not match what it claims): ``error: ...`` on one line, exit 2.
- :class:`Interrupted`: Ctrl-C during training; a checkpoint was written: exit 130.
- :class:`Diverged`: training stopped on a NaN or exploding loss: exit 1.
- :class:`ParityError`: an export whose onnxruntime output disagrees with torch: exit 1.

The CLI maps every :class:`NpcskillsError` in one place (``npcskills.cli.main``) by its
``exit_code`` and ``prefix``; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

from pathlib import Path


class NpcskillsError(Exception):
    """An expected failure: one line on stderr, ``prefix`` + message, exit ``exit_code``."""

    exit_code = 1
    prefix = "error: "


class UserError(NpcskillsError):
    """A mistake in the user's input; the message names the file, field or row."""

    exit_code = 2


class Interrupted(NpcskillsError):
    """Ctrl-C: a checkpoint was written; the run can be resumed."""

    exit_code = 130
    prefix = ""

    def __init__(self, run_dir: Path) -> None:
        super().__init__(
            f"interrupted; checkpoint written. Resume with: npcskills train --resume {run_dir}"
        )
        self.run_dir = run_dir


class Diverged(NpcskillsError):
    """Training stopped on a NaN or exploding loss."""


class ParityError(NpcskillsError):
    """onnxruntime and torch disagree: the export refuses and writes nothing."""
