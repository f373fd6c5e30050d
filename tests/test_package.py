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


def test_no_merge_conflict_markers_in_tracked_files() -> None:
    """A conflict left in a merge ships silently in docs (it once did, in docs/method.md)."""
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    listed = subprocess.run(
        ["git", "ls-files"], capture_output=True, text=True, cwd=root, timeout=60
    )
    if listed.returncode != 0:  # not a git checkout (an sdist): nothing to scan
        return
    markers = ("<<<<<<< ", ">>>>>>> ")
    found = []
    for name in listed.stdout.splitlines():
        path = root / name
        if path.suffix not in {".py", ".md", ".yaml", ".yml", ".toml", ".txt", ".cfg", ""}:
            continue
        if not path.is_file():
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if line.startswith(markers) or line == "=======":
                found.append(f"{name}:{number}")
    assert not found, f"merge conflict markers at {found}"
