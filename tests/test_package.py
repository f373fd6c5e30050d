"""Packaging promises: importing has no side effects, and the assets install inside the package."""

from __future__ import annotations

import subprocess
import sys
import tempfile


def _fresh(code: str) -> str:
    """Run ``code`` in a new interpreter, outside the repository (so only installed code counts)."""
    with tempfile.TemporaryDirectory() as elsewhere:
        result = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=elsewhere
        )
    assert result.returncode == 0, result.stderr
    return result.stdout.strip()


def test_import_does_not_load_torch_or_simulators_or_register_envs() -> None:
    out = _fresh(
        "import sys, npcskills, npcskills.cli, npcskills.data.dataset, npcskills.data.traces\n"
        "heavy = [m for m in ('torch', 'mujoco', 'pymunk', 'onnxruntime') if m in sys.modules]\n"
        "import gymnasium as gym\n"
        "print(heavy, [k for k in gym.registry if k.startswith('npcskills')])"
    )
    assert out == "[] []"


def test_envs_module_registers_ids_without_loading_simulators() -> None:
    out = _fresh(
        "import sys, gymnasium as gym, npcskills.envs\n"
        "print(sorted(k for k in gym.registry if k.startswith('npcskills')),"
        " 'mujoco' in sys.modules, 'pymunk' in sys.modules)"
    )
    assert (
        out
        == "['npcskills/Quadruped-v0', 'npcskills/Runner-v0', 'npcskills/Walker-v0'] False False"
    )


def test_exporters_and_assets_live_inside_the_package() -> None:
    out = _fresh(
        "import importlib.util, importlib.resources as r\n"
        "print(importlib.util.find_spec('exporters') is None,"
        " importlib.util.find_spec('npcskills.exporters') is not None,"
        " (r.files('npcskills.assets') / 'quadruped.xml').is_file())"
    )
    assert out == "True True True"
