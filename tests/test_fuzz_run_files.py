"""Tampered, hostile and extreme run directories, reports, exports and runtime inputs, as a
table (issues 9 and 27): every case names its input, the exit code it must give and the words
its one line must hold. The next command added to the CLI is held to the same bar by adding
rows.

The cases run in-process through the real entry point (``npcskills.cli.main``, which maps
every expected error to one line and its exit code), on copies of one tiny trained,
evaluated and exported run made once per module; the few that need a process of their own
(``ulimit -f``, a second training process) are marked slow.
"""

from __future__ import annotations

import base64
import errno
import hashlib
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml
from test_training import write_config

from npcskills import rundir
from npcskills.errors import UserError

Run = Callable[..., tuple[int, str, str]]
SCRIPT = "<script>alert(1)</script>"
LONG_NAME = "n" * 300  # over NAME_MAX (255)
LONG_PATH = "/".join(["d" * 200] * 23)  # 4.6 kB, over PATH_MAX (4096)
DEEP = "[" * 5000 + "]" * 5000  # JSON or YAML nested 5000 levels (Python's parsers recurse)
PRECIOUS = "precious: a file of the user's, outside the run\n"


# -- the run every case starts from ---------------------------------------------------------
@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A tiny completed run with its evaluation and its export (bundle), the config it was
    trained from, and a second export of another flavor (other bytes, same run)."""
    from npcskills.exporters.onnx import export

    from npcskills.evaluate.command import run_eval
    from npcskills.train.lifecycle import train

    root = tmp_path_factory.mktemp("fuzz")
    config = write_config(root / "c.yaml", root / "cache", policy_steps=30, outer_iterations=2)
    run = train(config, out=root / "run", quiet=True).run_dir
    export(run, run / "onnx", bundle=True)
    export(run, root / "godot", flavor="godot")
    run_eval(run, episodes=2, seed=0, baseline=None, blocked=False)
    secret = root / "secret.png"
    secret.write_bytes(b"\x89PNG\r\n\x1a\nSECRET" + bytes(range(64)))
    secrets = root / "secrets.csv"
    secrets.write_text("password,hunter2\n1,2\n")
    return {"root": root, "config": config, "run": run, "godot": root / "godot", "secret": secret,
            "secrets": secrets}


@dataclass
class Case:
    """One row: ``mutate(copy, made)`` changes a copy of the run and returns the CLI
    arguments; the command must exit ``code`` with one line holding every word of ``words``
    (no line when ``code`` is 0), and ``check(copy, made)`` looks at what it left."""

    name: str
    mutate: Callable[[Path, dict[str, Path]], list[str]]
    code: int
    words: tuple[str, ...]
    check: Callable[[Path, dict[str, Path]], None] | None = None
    patches: dict[str, Any] = field(default_factory=dict)


def edit_json(path: Path, change: Callable[[Any], Any]) -> None:
    """Change the JSON document in ``path`` in place (``change``'s result is ignored)."""
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def set_key(path: Path, key: str, value: Any) -> None:
    edit_json(path, lambda d: d.__setitem__(key, value))


def edit_policies(run: Path, key: str, value: Any) -> None:
    payload = torch.load(run / rundir.POLICIES, weights_only=True)
    payload[key] = value
    torch.save(payload, run / rundir.POLICIES)


def edit_checkpoint(run: Path, change: Callable[[dict[str, Any]], None]) -> None:
    state = torch.load(run / rundir.CHECKPOINT, weights_only=True)
    change(state)
    torch.save(state, run / rundir.CHECKPOINT)


def unfinished(run: Path) -> Path:
    """The run as training leaves it before its end: no summary (the checkpoint is at
    'done', so a resume only writes the end files: seconds)."""
    (run / rundir.SUMMARY).unlink()
    return run


def report(run: Path) -> list[str]:
    return ["report", str(run)]


def export_args(run: Path) -> list[str]:
    return ["export", "--format", "onnx", "--run", str(run), "--out", str(run / "out")]


def demo(run: Path) -> list[str]:
    return ["demo", str(run / "onnx"), "--episodes", "1"]


def resume(run: Path) -> list[str]:
    return ["train", "--resume", str(run), "--quiet"]


def set_manifest_file(export_dir: Path, index: int, file: str, target: Path) -> None:
    """Point manifest entry ``index`` at ``file``, with ``target``'s true sha256 (so that
    only the path check can refuse it)."""
    digest = hashlib.sha256(target.read_bytes()).hexdigest()

    def change(m: dict[str, Any]) -> None:
        m["files"][index]["file"] = file
        m["files"][index]["sha256"] = digest

    edit_json(export_dir / "manifest.json", change)


def set_asset_metadata(export_dir: Path, file: str, key: str, value: str) -> None:
    import onnx

    model = onnx.load(export_dir / file)
    for prop in model.metadata_props:
        if prop.key == key:
            prop.value = value
    (export_dir / file).write_bytes(model.SerializeToString())
    entries = json.loads((export_dir / "manifest.json").read_text())["files"]
    index = next(i for i, e in enumerate(entries) if e["file"] == file)
    set_manifest_file(export_dir, index, file, export_dir / file)


def page(run: Path) -> str:
    path = run / "report.html"
    return path.read_text() if path.exists() else ""


def no_script(run: Path, made: dict[str, Path]) -> None:
    assert "<script" not in page(run)


def secret_not_embedded(run: Path, made: dict[str, Path]) -> None:
    secret = base64.b64encode(made["secret"].read_bytes()).decode()
    assert secret not in page(run)


def loads_as_before(export_dir: Path) -> Callable[[Path, dict[str, Path]], None]:
    """The export in ``export_dir`` (relative to the copy) still loads, byte for byte."""

    def check(run: Path, made: dict[str, Path]) -> None:
        from npcskills.runtime import SkillSet

        folder = run / export_dir
        original = made["run"] / "onnx"
        assert sorted(p.name for p in folder.iterdir()) == sorted(
            p.name for p in original.iterdir())
        for p in original.iterdir():
            assert (folder / p.name).read_bytes() == p.read_bytes(), p.name
        assert len(SkillSet.load(folder)) == 3
        assert not [p.name for p in folder.parent.iterdir() if ".new-" in p.name]  # cleaned up

    return check


def summary_traces(value: str) -> Callable[[Path, dict[str, Path]], list[str]]:
    def mutate(run: Path, made: dict[str, Path]) -> list[str]:
        edit_json(run / rundir.SUMMARY, lambda s: s["data"].__setitem__("traces", value))
        return ["eval", str(run), "--episodes", "2"]

    return mutate


def pictures_plus(entry: Callable[[Path, dict[str, Path]], str]) -> Callable[..., list[str]]:
    def mutate(run: Path, made: dict[str, Path]) -> list[str]:
        name = entry(run, made)
        edit_json(run / "eval" / "eval.json", lambda e: e["pictures"].append(name))
        return report(run)

    return mutate


def link_to_secret(run: Path, made: dict[str, Path]) -> str:
    os.symlink(made["secret"], run / "eval" / "link.png")
    return "link.png"


def fail_fsync(at_call: int) -> Callable[[int], None]:
    """An ``os.fsync`` that reports a full disk from its ``at_call``-th call on."""
    calls = {"n": 0}
    real = os.fsync

    def fsync(fd: int) -> None:
        calls["n"] += 1
        if calls["n"] >= at_call:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(fd)

    return fsync


def reexport_other_flavor(run: Path, made: dict[str, Path]) -> list[str]:
    return ["export", "--format", "onnx", "--run", str(run), "--out", str(run / "onnx"),
            "--flavor", "godot"]


def copy_in_godot_file(run: Path, made: dict[str, Path]) -> list[str]:
    shutil.copy(made["godot"] / "skill_0.onnx", run / "elsewhere.onnx")
    set_manifest_file(run / "onnx", 0, "../elsewhere.onnx", run / "elsewhere.onnx")
    return demo(run)


def absolute_manifest_entry(run: Path, made: dict[str, Path]) -> list[str]:
    target = made["godot"] / "skill_0.onnx"
    set_manifest_file(run / "onnx", 0, str(target), target)
    return demo(run)


def symlinked_manifest_entry(run: Path, made: dict[str, Path]) -> list[str]:
    (run / "onnx" / "skill_0.onnx").unlink()
    os.symlink(made["godot"] / "skill_0.onnx", run / "onnx" / "skill_0.onnx")
    set_manifest_file(run / "onnx", 0, "skill_0.onnx", made["godot"] / "skill_0.onnx")
    return demo(run)


def drop_skill_0(run: Path, made: dict[str, Path]) -> list[str]:
    edit_json(run / "onnx" / "manifest.json",
              lambda m: m.__setitem__("files", [f for f in m["files"] if f["skill"] != 0]))
    return demo(run)


def edit_config(run: Path, made: dict[str, Path]) -> list[str]:
    config = yaml.safe_load((run / rundir.CONFIG).read_text())
    config["epsilon"] = 0.7
    (run / rundir.CONFIG).write_text(yaml.safe_dump(config))
    return resume(unfinished(run))


def pickled_policies(run: Path, made: dict[str, Path]) -> list[str]:
    payload = torch.load(run / rundir.POLICIES, weights_only=True)
    payload["extra"] = Path("x")  # a Python object: only an unrestricted unpickler loads it
    torch.save(payload, run / rundir.POLICIES)
    return export_args(run)


def truncate(name: str) -> Callable[[Path], None]:
    def cut(run: Path) -> None:
        data = (run / name).read_bytes()
        (run / name).write_bytes(data[: len(data) // 2])

    return cut


def then(
    change: Callable[[Path], Any], args: Callable[[Path], list[str]]
) -> Callable[[Path, dict[str, Path]], list[str]]:
    def mutate(run: Path, made: dict[str, Path]) -> list[str]:
        change(run)
        return args(run)

    return mutate


def policies_field(key: str, value: Any, expected: str) -> Case:
    """``policies.pt``'s ``key`` set to ``value``: export names the field and the type."""
    return Case(f"export: policies {key} is {value!r}",
                then(lambda r: edit_policies(r, key, value), export_args),
                2, ("policies.pt", f"'{key}'", expected))


CASES = [
    # -- security: the report carries nothing unescaped, and nothing from outside its run
    Case("report: summary skills is a script",
         then(lambda r: set_key(r / rundir.SUMMARY, "skills", SCRIPT), report),
         2, ("summary.json", "'skills'", "expected an integer"), no_script),
    Case("report: eval episodes is a script",
         then(lambda r: set_key(r / "eval" / "eval.json", "episodes", SCRIPT), report),
         2, ("eval.json", "'episodes'", "expected an integer"), no_script),
    Case("report: eval seed is a script",
         then(lambda r: set_key(r / "eval" / "eval.json", "seed", SCRIPT), report),
         2, ("eval.json", "'seed'", "expected an integer"), no_script),
    Case("report: summary algorithm is a number",
         then(lambda r: set_key(r / rundir.SUMMARY, "algorithm", 5), report),
         2, ("summary.json", "'algorithm'", "expected text")),
    Case("report: summary epsilon is text",
         then(lambda r: set_key(r / rundir.SUMMARY, "epsilon", "<b>x</b>"), report),
         2, ("summary.json", "'epsilon'", "expected a number")),
    Case("report: summary policy_selection steps are scripts",
         then(lambda r: set_key(r / rundir.SUMMARY, "policy_selection",
                                {"episodes": 2, "chosen_step": [SCRIPT]}), report),
         2, ("summary.json", "'chosen_step'", "expected integers"), no_script),
    Case("report: summary policy_selection is a script",
         then(lambda r: set_key(r / rundir.SUMMARY, "policy_selection", SCRIPT), report),
         2, ("summary.json", "'policy_selection'", "expected an object"), no_script),
    Case("report: summary env is a script (text: escaped)",
         then(lambda r: set_key(r / rundir.SUMMARY, "env", SCRIPT), report), 0, (), no_script),
    Case("report: a style feature named as a script (escaped)",
         then(lambda r: edit_json(r / "eval" / "eval.json", lambda e: [
             s["style"].__setitem__(SCRIPT, 1.0) for s in e["skills"]]), report),
         0, (), no_script),
    Case("report: picture ../../secret.png", pictures_plus(lambda r, m: "../../secret.png"),
         2, ("pictures[", "leaves", "eval"), secret_not_embedded),
    Case("report: picture by absolute path", pictures_plus(lambda r, m: str(m["secret"])),
         2, ("pictures[", "leaves"), secret_not_embedded),
    Case("report: picture is a link out of eval/", pictures_plus(link_to_secret),
         2, ("pictures[", "link", "outside"), secret_not_embedded),
    Case("report: picture entry is a number", pictures_plus(lambda r, m: 5),  # type: ignore
         2, ("pictures", "expected file names")),
    Case("report: eval.json skills is not a list",
         then(lambda r: set_key(r / "eval" / "eval.json", "skills", "x"), report),
         2, ("eval.json", "'skills'", "expected a list")),
    # -- security: the manifest's files stay inside the export folder
    Case("demo: manifest entry is an absolute path (true sha256)", absolute_manifest_entry,
         2, ("manifest.json", "files[0].file", "leaves")),
    Case("demo: manifest entry climbs out with ..", copy_in_godot_file,
         2, ("manifest.json", "files[0].file", "leaves")),
    Case("demo: manifest entry is a link out of the folder", symlinked_manifest_entry,
         2, ("files[0].file", "link", "outside")),
    Case("demo: manifest files are strings",
         then(lambda r: set_key(r / "onnx" / "manifest.json", "files", ["skill_0.onnx"]), demo),
         2, ("manifest.json", "'files' must be a list of entries")),
    Case("demo: asset obs.names is \"5\"",
         then(lambda r: set_asset_metadata(r / "onnx", "skill_0.onnx", "obs.names", '"5"'),
              demo), 2, ("skill_0.onnx", "'obs.names' must be a JSON list of names")),
    Case("demo: asset obs.names is 5",
         then(lambda r: set_asset_metadata(r / "onnx", "skill_0.onnx", "obs.names", "5"), demo),
         2, ("skill_0.onnx", "'obs.names' must be a JSON list of names")),
    Case("demo: manifest without skill 0", drop_skill_0,
         2, ("manifest.json", "skill 0 is missing")),
    # -- security: a summary cannot make eval read another file
    Case("eval: summary traces ../../etc/passwd", summary_traces("../../etc/passwd"),
         2, ("data.traces", "not a .npz or .csv", "not read")),
    Case("eval: summary traces is a CSV of secrets",
         lambda r, m: summary_traces(str(m["secrets"]))(r, m),
         2, ("data.traces", "not the file this run trained on", "not read"),
         lambda r, m: None),
    Case("eval: summary traces is another real .npz",
         lambda r, m: summary_traces(str(next((m["root"] / "cache").glob("*dataset*.npz"))))(
             r, m), 2, ("data.traces", "not the file this run trained on", "not read")),
    # -- tampered run files: one line, exit 2
    Case("eval: summary.json is a list",
         then(lambda r: (r / rundir.SUMMARY).write_text("[1, 2]"),
              lambda r: ["eval", str(r)]), 2, ("summary.json", "expected a JSON object")),
    policies_field("skills", 3.7, "expected a count"),
    policies_field("skills", "three", "expected a count"),
    policies_field("hidden", 32, "expected a list of layer sizes"),
    policies_field("observation_names", "xy", "expected a list of names"),
    policies_field("obs_mean", [0.0, 1.0], "expected a tensor"),
    policies_field("policies", [1, 2], "expected a dict of tensors"),
    Case("export: policies.pt holds a pickled object", pickled_policies,
         2, ("policies.pt", "pickled Python objects")),
    Case("export: policies.pt truncated", then(truncate(rundir.POLICIES), export_args),
         2, ("policies.pt", "cannot be read")),
    Case("resume: checkpoint.pt truncated",
         then(lambda r: truncate(rundir.CHECKPOINT)(unfinished(r)), resume),
         2, ("checkpoint.pt", "cannot be read")),
    Case("resume: checkpoint.pt missing",
         then(lambda r: (unfinished(r) / rundir.CHECKPOINT).unlink(), resume),
         2, ("no checkpoint to resume from", "start it over")),
    Case("resume: checkpoint phase is bogus (was an endless loop)",
         then(lambda r: edit_checkpoint(unfinished(r), lambda s: s["trainer"].__setitem__(
             "phase", "bogus")), resume), 2, ("checkpoint.pt", "phase 'bogus'")),
    Case("resume: checkpoint step is text",
         then(lambda r: edit_checkpoint(unfinished(r), lambda s: s["trainer"].__setitem__(
             "step", "x")), resume), 2, ("checkpoint.pt", "step is 'x'")),
    Case("resume: checkpoint lacks a trainer field",
         then(lambda r: edit_checkpoint(unfinished(r), lambda s: s["trainer"].pop("mu")),
              resume), 2, ("checkpoint.pt", "does not fit", "KeyError")),
    Case("resume: checkpoint is a list",
         then(lambda r: torch.save([1], unfinished(r) / rundir.CHECKPOINT), resume),
         2, ("checkpoint.pt", "not a checkpoint")),
    Case("resume: config.yaml edited", edit_config,
         2, ("config.yaml", "edited since the run started", "'epsilon'", "0.7", "0.5")),
    Case("eval: metrics.jsonl has a line that is not JSON",
         then(lambda r: (r / rundir.METRICS).write_text(
             (r / rundir.METRICS).read_text() + "{not json\n"), lambda r: ["eval", str(r)]),
         2, ("metrics.jsonl", "line 3", "not JSON")),
    Case("eval: metrics.jsonl has a text figure",
         then(lambda r: (r / rundir.METRICS).write_text(
             '{"train/kl/0": "x"}\n' + (r / rundir.METRICS).read_text()),
              lambda r: ["eval", str(r)]), 2, ("metrics.jsonl", "line 1", "numbers")),
    Case("eval: metrics.jsonl is not UTF-8",
         then(lambda r: (r / rundir.METRICS).write_bytes(b"\xff\xfe\n"),
              lambda r: ["eval", str(r)]), 2, ("metrics.jsonl", "not UTF-8")),
    Case("eval: ratios.npz missing (checked before the rollouts)",
         then(lambda r: (r / rundir.RATIOS).unlink(), lambda r: ["eval", str(r)]),
         2, ("ratios.npz",),
         patches={"npcskills.evaluate.command.evaluate": "no rollouts"}),
    Case("eval: checkpoint.pt missing (eval does not need it)",
         then(lambda r: (r / rundir.CHECKPOINT).unlink(), lambda r: ["eval", str(r)]),
         0, ()),
    # -- data kept: a failed write keeps what was there
    Case("export: re-export fails on a full disk midway",
         reexport_other_flavor, 2, ("disk full", "the earlier export", "is kept"),
         loads_as_before(Path("onnx")), patches={"os.fsync": lambda: fail_fsync(2)}),
    Case("export: into a folder of other files",
         then(lambda r: (r / "out").mkdir() or (r / "out" / "notes.txt").write_text("mine"),
              export_args), 2, ("holds files but no manifest.json",)),
    Case("eval: a full disk while writing eval/",
         lambda r, m: ["eval", str(r)], 2, ("disk full", "the earlier evaluation", "kept"),
         lambda r, m: None if (r / "eval" / "eval.json").read_bytes() == (
             m["run"] / "eval" / "eval.json").read_bytes() else pytest.fail("eval/ changed"),
         patches={"os.fsync": lambda: fail_fsync(3)}),
    Case("resume: a full disk while writing the run's end files",
         then(unfinished, resume), 2, ("policies.pt", "disk full", "earlier file is kept"),
         lambda r, m: None if (r / rundir.POLICIES).read_bytes() == (
             m["run"] / rundir.POLICIES).read_bytes() and not rundir.is_completed(r)
         else pytest.fail("policies.pt changed, or the run counts as completed"),
         patches={"os.fsync": lambda: fail_fsync(1)}),
    Case("collect: a full disk", lambda r, m: ["collect", "runner", "-o", str(r / "d.npz"),
                                               "--episodes", "2", "--quiet"],
         2, ("d.npz", "disk full"), patches={"os.fsync": lambda: fail_fsync(1)}),
    # -- names and paths too long
    Case("collect: a 300-character file name",
         lambda r, m: ["collect", "runner", "-o", str(r / f"{LONG_NAME}.npz"), "--episodes",
                       "2", "--quiet"], 2, ("too long",)),
    Case("collect: a 4.6 kB path",
         lambda r, m: ["collect", "runner", "-o", str(r / LONG_PATH / "x.npz"), "--episodes",
                       "2", "--quiet"], 2, ("too long",)),
    Case("train: a 300-character run directory",
         lambda r, m: ["train", str(m["config"]), "--out", str(r / LONG_NAME), "--quiet"],
         2, ("too long",)),
    Case("train: a 4.6 kB run directory",
         lambda r, m: ["train", str(m["config"]), "--out", str(r / LONG_PATH), "--quiet"],
         2, ("too long",)),
    Case("export: a 300-character output folder",
         lambda r, m: ["export", "--format", "onnx", "--run", str(r), "--out",
                       str(r / LONG_NAME)], 2, ("too long",)),
    Case("eval: a 4.6 kB run path", lambda r, m: ["eval", str(r / LONG_PATH)],
         2, ("too long",)),
    Case("report: a 4.6 kB run path", lambda r, m: ["report", str(r / LONG_PATH)],
         2, ("too long",)),
    Case("demo: a 300-character GIF name",
         lambda r, m: ["demo", str(r / "onnx"), "--episodes", "1", "--gif",
                       str(r / f"{LONG_NAME}.gif")], 2, ("too long",)),
]


def victim(run: Path) -> Path:
    """A file of the user's outside the run folder (what a planted link points at)."""
    path = run.parent / "victim.txt"
    path.write_text(PRECIOUS)
    return path


def plant_link(name: str, then_args: Callable[[Path], list[str]]) -> Callable[..., list[str]]:
    """The run's ``name`` replaced by a symbolic link to :func:`victim`."""

    def mutate(run: Path, made: dict[str, Path]) -> list[str]:
        args = then_args(run)
        target = run / name
        if os.path.lexists(target):
            target.unlink()
        os.symlink(victim(run), target)
        return args

    return mutate


def victim_untouched(run: Path, made: dict[str, Path]) -> None:
    assert (run.parent / "victim.txt").read_text() == PRECIOUS


def lock_link_in_a_new_run(run: Path, made: dict[str, Path]) -> list[str]:
    """``train --out`` into a new folder that holds a train.lock linked to :func:`victim`."""
    out = run / "fresh"
    out.mkdir()
    os.symlink(victim(run), out / rundir.LOCK)
    return ["train", str(made["config"]), "--out", str(out), "--quiet"]


def fifo(relative: str) -> Callable[[Path], None]:
    def make(run: Path) -> None:
        path = run / relative
        if os.path.lexists(path):
            path.unlink()
        os.mkfifo(path)

    return make


def collect_into_folder_of_files(run: Path, made: dict[str, Path]) -> list[str]:
    (run / "mydir").mkdir()
    (run / "mydir" / "notes.txt").write_text("mine")
    return ["collect", "runner", "-o", str(run / "mydir"), "--episodes", "2", "--quiet"]


def notes_kept(run: Path, made: dict[str, Path]) -> None:
    assert (run / "mydir" / "notes.txt").read_text() == "mine"


def link_summary_to_another_run(run: Path, made: dict[str, Path]) -> list[str]:
    (run / rundir.SUMMARY).unlink()
    os.symlink(made["run"] / rundir.SUMMARY, run / rundir.SUMMARY)
    return report(run)


ISSUE_27 = [
    # -- security: nothing is written through a link planted in a run folder (holes 2 and 3)
    Case("resume: train.lock is a link to a file elsewhere",
         plant_link(rundir.LOCK, lambda r: resume(unfinished(r))), 2,
         ("train.lock", "symbolic link"), victim_untouched),
    Case("train --out: train.lock is a link to a file elsewhere", lock_link_in_a_new_run, 2,
         ("train.lock", "symbolic link"), victim_untouched),
    Case("resume: train.log is a link to a file elsewhere",
         plant_link(rundir.LOG, lambda r: resume(unfinished(r))), 2,
         ("train.log", "symbolic link"), victim_untouched),
    # -- security: collect never empties a folder it did not write (hole 4)
    Case("collect: into a folder of other files", collect_into_folder_of_files, 2,
         ("mydir", "not a dataset npcskills wrote", "new or empty folder"), notes_kept),
    # -- reads that must stay inside their folder
    Case("report: summary.json is a link to another run's", link_summary_to_another_run, 2,
         ("summary.json", "symbolic link")),
    # -- JSON and YAML bounded (RecursionError tracebacks before)
    Case("report: eval.json nested 5000 deep",
         then(lambda r: (r / "eval" / "eval.json").write_text(DEEP), report), 2,
         ("eval.json", "nested deeper than 64")),
    Case("eval: metrics.jsonl has a line nested 5000 deep",
         then(lambda r: (r / rundir.METRICS).write_text(DEEP + "\n"),
              lambda r: ["eval", str(r), "--episodes", "2"]), 2,
         ("metrics.jsonl", "line 1", "nested deeper than 64"),
         patches={"npcskills.evaluate.command.evaluate": "no rollouts"}),
    Case("demo: manifest.json nested 5000 deep",
         then(lambda r: (r / "onnx" / "manifest.json").write_text(DEEP), demo), 2,
         ("manifest.json", "nested deeper than 64")),
    Case("demo: asset obs.names nested 5000 deep",
         then(lambda r: set_asset_metadata(r / "onnx", "skill_0.onnx", "obs.names", DEEP), demo),
         2, ("skill_0.onnx", "'obs.names'", "nested deeper than 64")),
    Case("resume: config.yaml nested 5000 deep",
         then(lambda r: (unfinished(r) / rundir.CONFIG).write_text(f"hidden: {DEEP}\n"),
              resume), 2, ("config.yaml", "nested deeper than 64")),
    # -- what a path is, named (a named pipe was "missing")
    Case("report: summary.json is a named pipe", then(fifo(rundir.SUMMARY), report), 2,
         ("summary.json", "named pipe (FIFO)")),
    Case("report: a picture is a named pipe",
         pictures_plus(lambda r, m: fifo("eval/pipe.png")(r) or "pipe.png"), 2,
         ("pipe.png", "named pipe (FIFO)")),
    Case("demo: a listed skill file is a named pipe", then(fifo("onnx/skill_0.onnx"), demo), 2,
         ("skill_0.onnx", "named pipe (FIFO)")),
]
CASES += ISSUE_27


def _no_rollouts(*args: Any, **kwargs: Any) -> Any:
    raise AssertionError("the rollouts ran before the run's files were checked")


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_case(
    case: Case, made: dict[str, Path], tmp_path: Path, run_cli: Run,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    run = tmp_path / "run"
    shutil.copytree(made["run"], run, symlinks=True)
    args = case.mutate(run, made)
    for target, value in case.patches.items():
        if value == "no rollouts":
            monkeypatch.setattr(target, _no_rollouts)
        else:
            monkeypatch.setattr(target, value())
    code, _, err = run_cli(*args)
    lines = err.strip().splitlines()
    print(f"CASE {case.name} | exit {code} | {lines[0][:160] if lines else ''}")  # pytest -s
    assert "Traceback" not in err, err
    assert code == case.code, err
    if case.code != 0:
        assert len(lines) == 1, err
        for word in case.words:
            assert word in lines[0], (word, lines[0])
    if case.check is not None:
        case.check(run, made)


# -- runs that stop before their first checkpoint, the lock, changed data ---------------------
def test_a_run_that_failed_before_its_first_checkpoint_starts_over(
    made: dict[str, Path], tmp_path: Path, run_cli: Run
) -> None:
    """Bad data: the run folder holds config.yaml and train.log only. `--resume` says why it
    cannot, and the same command, fixed, starts the run over in that folder."""
    raw = yaml.safe_load(made["config"].read_text())
    bad = tmp_path / "bad.npz"  # a zip of arrays, so the preflight path check passes it
    np.savez(bad, x=np.zeros(3))
    raw["data"]["dataset"] = str(bad)
    config = tmp_path / "c.yaml"
    config.write_text(yaml.safe_dump(raw))
    out = tmp_path / "run"
    code, _, err = run_cli("train", str(config), "--out", str(out), "--quiet")
    assert code == 2 and "bad.npz" in err, err
    assert not rundir.has_run(out) and (out / rundir.CONFIG).exists()
    code, _, err = run_cli("train", "--resume", str(out), "--quiet")
    assert code == 2 and "start it over" in err and len(err.strip().splitlines()) == 1
    raw["data"]["dataset"] = None
    config.write_text(yaml.safe_dump(raw))
    code, _, err = run_cli("train", str(config), "--out", str(out), "--quiet")
    assert code == 0, err
    assert rundir.is_completed(out) and "starting over" in (out / rundir.LOG).read_text()
    assert not (out / rundir.LOCK).exists()  # released


def test_ctrl_c_during_collection_leaves_a_folder_the_same_command_reuses(
    made: dict[str, Path], tmp_path: Path, run_cli: Run, monkeypatch: pytest.MonkeyPatch
) -> None:
    import npcskills.train.lifecycle

    def interrupted(*args: Any, **kwargs: Any) -> Any:
        raise KeyboardInterrupt

    out = tmp_path / "run"
    with monkeypatch.context() as m:
        m.setattr(npcskills.train.lifecycle, "prepare", interrupted)
        code, _, err = run_cli("train", str(made["config"]), "--out", str(out), "--quiet")
    assert code == 130 and "Traceback" not in err
    code, _, err = run_cli("train", str(made["config"]), "--out", str(out), "--quiet")
    assert code == 0, err


def test_a_second_writer_is_refused_naming_the_holder(
    made: dict[str, Path], tmp_path: Path, run_cli: Run
) -> None:
    run = unfinished(Path(shutil.copytree(made["run"], tmp_path / "run")))
    with rundir.RunLock(run):  # this process trains it, as far as the lock can tell
        code, _, err = run_cli(*resume(run))
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert f"process {os.getpid()} is training this run" in err
    assert not rundir.is_completed(run)
    starting = tmp_path / "starting"  # a run still before its first checkpoint
    starting.mkdir()
    with rundir.RunLock(starting):
        code, _, err = run_cli("train", str(made["config"]), "--out", str(starting), "--quiet")
        assert code == 2 and f"process {os.getpid()} is training this run" in err
    assert not (starting / rundir.CONFIG).exists()


def test_a_stale_lock_of_a_dead_process_is_taken_over(
    made: dict[str, Path], tmp_path: Path, run_cli: Run
) -> None:
    run = unfinished(Path(shutil.copytree(made["run"], tmp_path / "run")))
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    pid = int(dead.stdout)
    (run / rundir.LOCK).write_text(f"{pid}\n")  # what kill -9 leaves: the file, no flock
    code, _, err = run_cli(*resume(run))
    assert code == 0, err
    assert f"took over {rundir.LOCK} from process {pid}" in (run / rundir.LOG).read_text()


def test_resume_refuses_changed_data_unless_asked(
    made: dict[str, Path], tmp_path: Path, run_cli: Run
) -> None:
    run = unfinished(Path(shutil.copytree(made["run"], tmp_path / "run")))
    started = json.loads((made["run"] / rundir.SUMMARY).read_text())["data"]
    dataset = Path(started["dataset"])
    original = dataset.read_bytes()  # the module's cached dataset: put back below
    try:
        with np.load(dataset, allow_pickle=False) as f:
            arrays = dict(f)
        arrays["observations"] = arrays["observations"].copy()
        arrays["observations"][0, 0] += 0.5
        np.savez(dataset, **arrays)
        new = hashlib.sha256(dataset.read_bytes()).hexdigest()
        code, _, err = run_cli(*resume(run))
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        for word in (str(dataset), started["dataset_sha256"], new, "--allow-dataset-change"):
            assert word in err
        code, _, err = run_cli(*resume(run), "--allow-dataset-change")
        assert code == 0, err
        assert json.loads((run / rundir.SUMMARY).read_text())["data"]["dataset_sha256"] == new
        assert "going on with the new data" in (run / rundir.LOG).read_text()
    finally:
        dataset.write_bytes(original)


# -- the runtime ------------------------------------------------------------------------------
def test_runtime_bounds_threads_before_opening_anything(made: dict[str, Path]) -> None:
    from npcskills.runtime import MAX_THREADS, SkillPolicy, SkillSet

    for threads in (10**6, 0, 2.0, True):
        with pytest.raises(UserError, match=f"threads must be an integer from 1 to {MAX_THREADS}"):
            SkillSet.load(made["run"] / "onnx", threads=threads)  # type: ignore[arg-type]
    with pytest.raises(UserError, match="threads must be"):
        SkillPolicy.load(made["run"] / "onnx" / "skill_0.onnx", threads=10**6)
    assert len(SkillSet.load(made["run"] / "onnx", threads=MAX_THREADS)) == 3


def test_runtime_says_once_when_observations_are_not_finite(made: dict[str, Path]) -> None:
    import warnings

    from npcskills.runtime import SkillSet

    skills = SkillSet.load(made["run"] / "onnx")
    obs = np.zeros((4, len(skills.observation_names)), np.float32)
    obs[2, 1] = np.nan
    with pytest.warns(RuntimeWarning, match=r"observation 'y' is nan \(row 2"):
        skills[0](obs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        skills[0](obs)  # once per asset
        obs[2, 1] = np.inf
        skills[0](obs)
    strict = SkillSet.load(made["run"] / "onnx", nonfinite="raise")
    with pytest.raises(UserError, match="observation 'y' is inf"):
        strict[1](obs)
    assert np.isfinite(strict[1](np.zeros_like(obs))).all()
    with pytest.raises(UserError, match="nonfinite must be one of warn, raise"):
        SkillSet.load(made["run"] / "onnx", nonfinite="ignore")


def test_runtime_refuses_float_skill_indices(made: dict[str, Path]) -> None:
    from npcskills.runtime import SkillSet

    skills = SkillSet.load(made["run"] / "onnx")
    assert skills.bundle is not None
    obs = np.zeros((2, len(skills.observation_names)), np.float32)
    with pytest.raises(UserError, match="skill indices must be integers, got float64"):
        skills.bundle(obs, skills=[1.7, 0.0])
    got = skills.bundle(obs, skills=np.array([1, 2], dtype=np.int32))
    assert np.allclose(got[0], skills[1](obs[0]), atol=1e-6)
    assert [p.skill_index for p in skills] == [0, 1, 2]  # skills[z] is skill z


# -- the file system's limits in a process of their own ---------------------------------------
def _npcskills(args: list[str], limit_kb: int, cwd: Path) -> subprocess.CompletedProcess[str]:
    command = " ".join(["ulimit", "-f", str(limit_kb), ";", sys.executable, "-m",
                        "npcskills.cli", *(f"'{a}'" for a in args)])
    env = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL="egl")
    return subprocess.run(["bash", "-c", command], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=600)


ULIMIT_CASES = [
    # (name, args from the copy, limit in kB, file that must be as before or absent)
    ("train", lambda r, m: ["train", str(m["config"]), "--out", str(r / "new"), "--quiet"], 60,
     None),
    # the godot files (~3 kB each) fit under 4 kB, its manifest (~6 kB) does not: midway
    ("export over an earlier export", lambda r, m: [
        "export", "--format", "onnx", "--run", str(r), "--out", str(r / "onnx"), "--flavor",
        "godot"], 4, "onnx"),
    ("collect", lambda r, m: ["collect", "runner", "-o", str(r / "d.npz"), "--episodes", "20",
                              "--quiet"], 40, None),
    ("eval", lambda r, m: ["eval", str(r), "--episodes", "2"], 40, "eval"),
]


@pytest.mark.slow
@pytest.mark.parametrize("name,args,limit,kept", ULIMIT_CASES, ids=[c[0] for c in ULIMIT_CASES])
def test_ulimit_f_gives_one_line_and_keeps_what_was_there(
    name: str, args: Callable[..., list[str]], limit: int, kept: str | None,
    made: dict[str, Path], tmp_path: Path,
) -> None:
    run = tmp_path / "run"
    shutil.copytree(made["run"], run, symlinks=True)
    result = _npcskills(args(run, made), limit, tmp_path)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and "disk full or file size limit (File too large)" in lines[0]
    if kept is not None:
        for p in (made["run"] / kept).iterdir():
            assert (run / kept / p.name).read_bytes() == p.read_bytes(), p.name


def test_a_checkpoint_past_the_file_size_limit_is_one_line_and_the_earlier_one_is_kept(
    tmp_path: Path,
) -> None:
    """torch.save's zip writer answers a write's EFBIG by raising ``RuntimeError: unexpected
    pos`` as it closes (the OSError its context); that is still the file system's limit."""
    (tmp_path / "checkpoint.pt").write_bytes(b"earlier")
    script = (
        "import torch; from pathlib import Path; from npcskills import rundir\n"
        "from npcskills.errors import UserError\n"
        "try:\n"
        "    rundir.save_checkpoint(Path('.'), rundir.Checkpoint("
        "{'w': torch.zeros(200_000)}, 1.0, {}))\n"
        "except UserError as exc:\n"
        "    print(exc)\n"
    )
    result = subprocess.run(["bash", "-c", f"ulimit -f 60; {sys.executable} -c \"{script}\""],
                            capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "cannot write it: disk full or file size limit (File too large)" in result.stdout
    assert "(the earlier file is kept)" in result.stdout
    assert (tmp_path / "checkpoint.pt").read_bytes() == b"earlier"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


# -- issue 27: the latest-run search, links replaced by atomic writes ---------------------------
def test_the_latest_run_search_skips_a_run_it_cannot_read_and_says_so(
    made: dict[str, Path], tmp_path: Path, run_cli: Run, monkeypatch: pytest.MonkeyPatch
) -> None:
    """One odd runs/*/summary.json (nested 5000 deep: a RecursionError traceback before) must
    not stop `npcskills export` (no --run) of every run: it is skipped with one warning."""
    shutil.copytree(made["run"], tmp_path / "runs" / "good", symlinks=True)
    (tmp_path / "runs" / "odd").mkdir()
    (tmp_path / "runs" / "odd" / rundir.SUMMARY).write_text(DEEP)
    (tmp_path / "runs" / "folder" / rundir.SUMMARY).mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli("export", "--format", "onnx", "--out", str(tmp_path / "out"))
    assert code == 0, err
    assert f"exported {Path('runs') / 'good'}" in out
    warnings = err.strip().splitlines()
    assert len(warnings) == 2 and all(w.startswith("warning: skipped runs/") for w in warnings)
    assert "odd" in err and "nested deeper than 64" in err and "is a folder" in err


def test_the_latest_run_search_names_a_named_pipe_instead_of_hanging(
    made: dict[str, Path], tmp_path: Path
) -> None:
    """A runs/*/summary.json that is a FIFO blocked the search's read for ever; in a process
    of its own, so that a hang fails the test instead of the suite."""
    shutil.copytree(made["run"], tmp_path / "runs" / "good", symlinks=True)
    (tmp_path / "runs" / "pipe").mkdir()
    os.mkfifo(tmp_path / "runs" / "pipe" / rundir.SUMMARY)
    try:
        done = subprocess.run(
            [sys.executable, "-c", "from npcskills.rundir import latest_run; print(latest_run())"],
            capture_output=True, text=True, cwd=tmp_path, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail("the search is still reading the named pipe after 60 s")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(Path("runs") / "good")
    assert "skipped runs/pipe" in done.stderr and "named pipe (FIFO)" in done.stderr


def test_atomic_writes_replace_a_planted_link_and_never_write_through_it(
    made: dict[str, Path], tmp_path: Path, run_cli: Run
) -> None:
    """policies.pt, ratios.npz and the other run files (metrics.jsonl, checkpoint.pt,
    summary.json) are written by renaming over the destination: a link planted there is
    replaced by the file, and its target is untouched. (The resume of a run at its last phase
    writes only its end files.)"""
    run = unfinished(Path(shutil.copytree(made["run"], tmp_path / "run")))
    for name in (rundir.POLICIES, rundir.RATIOS):
        target = tmp_path / f"target-{name}"
        target.write_text(PRECIOUS)
        (run / name).unlink()
        os.symlink(target, run / name)
    code, _, err = run_cli(*resume(run))
    assert code == 0, err
    for name in (rundir.POLICIES, rundir.RATIOS):
        assert not (run / name).is_symlink() and (run / name).stat().st_size > 0
        assert (tmp_path / f"target-{name}").read_text() == PRECIOUS
    assert rundir.is_completed(run)
