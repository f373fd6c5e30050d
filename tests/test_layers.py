"""The layers hold (docs/architecture.md): import-linter's contracts in pyproject.toml pass on
the tree, a deliberate violation is caught, and no module imports inside a function but the
ones allowed here (an optional extra, or the CLI's lazy command modules)."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

LOCAL_IMPORTS_ALLOWED: dict[str, set[str]] = {
    # the CLI: each command imports its module when it runs, so `npcskills --help` and
    # `import npcskills.cli` load no torch and stay fast (tests/test_package.py)
    "npcskills/cli.py": {"*"},
    # the sweep command is defined in the CLI's import; Ray (the [sweep] extra) and the
    # trainer load when a sweep runs
    "npcskills/sweep/command.py": {"*"},
    "npcskills/sweep/tune.py": {"*"},
    "npcskills/sweep/trial.py": {"*"},
    # the [record] extra
    "npcskills/record.py": {"pygame", "os"},
    # the [minari] extra: read only where a Minari dataset is
    "npcskills/data/minarifolder.py": {"minari"},
}
"""Module -> the modules it may import inside a function ("*": any)."""


def _lint(root: Path) -> subprocess.CompletedProcess[str]:
    """lint-imports on the tree at ``root`` (its packages first on the path)."""
    code = ("import sys; sys.path.insert(0, sys.argv.pop(1)); "
            "from importlinter.cli import lint_imports_command; lint_imports_command()")
    return subprocess.run([sys.executable, "-c", code, str(root), "--no-cache"], cwd=root,
                          capture_output=True, text=True, timeout=300)


def test_the_contracts_are_kept() -> None:
    result = _lint(REPO)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "broken" not in result.stdout.lower().replace("0 broken", "")


def test_a_deliberate_violation_is_caught(tmp_path: Path) -> None:
    """The trainer importing the evaluation (the cycle policy selection used to make) breaks
    the layers contract, named with the import's line."""
    copy = tmp_path / "repo"
    for name in ("npcskills", "exporters", "pyproject.toml"):
        source = REPO / name
        if source.is_dir():
            shutil.copytree(source, copy / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(source, copy / name)
    trainer = copy / "npcskills" / "train" / "trainer.py"
    trainer.write_text(trainer.read_text() + "\nfrom npcskills.evaluate import selection  # noqa\n")
    result = _lint(copy)
    out = result.stdout
    assert result.returncode != 0, out
    assert "npcskills.train.trainer -> npcskills.evaluate.selection" in out, out


def _local_imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in ast.walk(node):
                if isinstance(sub, ast.ImportFrom):
                    found.append((sub.lineno, sub.module or ""))
                elif isinstance(sub, ast.Import):
                    found += [(sub.lineno, alias.name) for alias in sub.names]
    return found


@pytest.mark.parametrize("package", ["npcskills", "exporters"])
def test_no_import_inside_a_function_but_the_allowed(package: str) -> None:
    stray = []
    for path in sorted((REPO / package).rglob("*.py")):
        rel = path.relative_to(REPO).as_posix()
        allowed = LOCAL_IMPORTS_ALLOWED.get(rel, set())
        for line, module in _local_imports(path):
            if "*" not in allowed and module.split(".")[0] not in allowed:
                stray.append(f"{rel}:{line} imports {module}")
    assert not stray, "\n".join(stray)
