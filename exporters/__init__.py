"""Export backends, by format name (installed as ``npcskills.exporters``).

``npcskills export --format NAME`` looks NAME up in :data:`FORMATS` and calls the backend's
``export`` function with the completed run (:class:`npcskills.rundir.CompletedRun`) and the options.
Backends load lazily: importing this package imports neither torch nor onnx, so the CLI
stays fast.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from npcskills.errors import UserError

FORMATS: dict[str, str] = {"onnx": "npcskills.exporters.onnx:export"}
"""Format name -> ``module:function`` of its backend."""


def backend(name: str) -> Callable[..., Any]:
    """The export function of format ``name`` (UserError if there is none)."""
    if name not in FORMATS:
        raise UserError(f"unknown export format '{name}'; known: {', '.join(FORMATS)}")
    module_name, function_name = FORMATS[name].split(":")
    function: Callable[..., Any] = getattr(importlib.import_module(module_name), function_name)
    return function
