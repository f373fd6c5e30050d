"""``npcskills.runtime`` (numpy + onnxruntime only), bad assets, ``npcskills demo`` and the
embedding example ``demos/embed_loop.py``."""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import onnx
import pytest
from npcskills.exporters.onnx import export
from test_training import write_config

from npcskills.errors import UserError
from npcskills.fileio import file_sha256
from npcskills.runtime import SkillPolicy, SkillSet

Run = Callable[..., tuple[int, str, str]]
REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny runner run (3 skills) exported with its bundle, once per session."""
    from npcskills.train.lifecycle import train

    root = tmp_path_factory.mktemp("runtime_run")
    config = write_config(root / "c.yaml", root / "cache")
    run_dir = train(config, out=root / "run", quiet=True).run_dir
    export(run_dir, root / "onnx", bundle=True)
    return root / "onnx"


def copy_export(exported: Path, to: Path) -> Path:
    shutil.copytree(exported, to)
    return to


def rewrite(path: Path, change: Callable[[onnx.ModelProto], None]) -> None:
    """Edit a model in place, and its manifest sha256, as a tool that damages it might."""
    model = onnx.load(path)
    change(model)
    onnx.save(model, path)
    manifest_path = path.parent / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    for entry in manifest["files"]:
        if entry["file"] == path.name:
            entry["sha256"] = file_sha256(path)
    manifest_path.write_text(json.dumps(manifest))


def set_prop(key: str, value: str | None) -> Callable[[onnx.ModelProto], None]:
    def change(model: onnx.ModelProto) -> None:
        props = [(p.key, p.value) for p in model.metadata_props if p.key != key]
        if value is not None:
            props.append((key, value))
        del model.metadata_props[:]
        onnx.helper.set_model_props(model, dict(props))

    return change


def one_line_error(call: Callable[[], object], *expected: str) -> str:
    with pytest.raises(UserError) as info:
        call()
    message = str(info.value)
    assert "\n" not in message
    for text in expected:
        assert text in message, message
    return message


def test_runtime_runs_without_torch(exported: Path) -> None:
    code = (
        "import sys, numpy as np\n"
        "from npcskills.runtime import SkillSet\n"
        "import npcskills.demo\n"
        f"skills = SkillSet.load({str(exported)!r})\n"
        "obs = np.zeros((5, 6), np.float32)\n"
        "a = skills[0](obs); b = skills.bundle(obs, np.array([0, 1, 2, 0, 1]))\n"
        "assert a.shape == (5, 2) and b.shape == (5, 2), (a.shape, b.shape)\n"
        "assert np.allclose(a[0], b[0]) and np.allclose(skills[1](obs)[1], b[1])\n"
        "print(sorted(m for m in ('torch', 'npcskills.train', 'npcskills.exporters')"
        " if m in sys.modules))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120, cwd=REPO)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_skill_policy_exposes_names_bounds_and_threads(exported: Path) -> None:
    skills = SkillSet.load(exported)
    assert len(skills) == 3 and skills.env_name == "runner" and skills.bundle is not None
    policy = skills[2]
    assert policy.observation_names == ("x", "y", "vx", "vy", "goal_dx", "goal_dy")
    assert policy.action_names == ("force_x", "force_y")
    assert policy.action_low.tolist() == [-1.0, -1.0] and policy.action_high.tolist() == [1.0, 1.0]
    assert (policy.skill_index, policy.skill_count, policy.control_dt) == (2, 3, 0.05)
    assert policy.env_id == "npcskills/Runner-v0" and not policy.is_bundle
    assert policy(np.zeros(6, np.float32)).shape == (2,)  # one observation, one action
    options = policy.session.get_session_options()
    assert (options.intra_op_num_threads, options.inter_op_num_threads) == (1, 1)
    two = SkillPolicy.load(exported / "skill_0.onnx", threads=2)
    assert two.session.get_session_options().intra_op_num_threads == 2


def test_a_policy_can_be_called_from_several_threads(exported: Path) -> None:
    import threading

    policy = SkillPolicy.load(exported / "bundle.onnx")
    rng = np.random.default_rng(0)
    batches = {n: (rng.standard_normal((n, 6)).astype(np.float32), np.arange(n) % 3)
               for n in (1, 3, 8)}
    expected = {n: policy(*batch) for n, batch in batches.items()}
    wrong: list[int] = []

    def work(n: int) -> None:
        for _ in range(300):
            if not np.array_equal(policy(*batches[n]), expected[n]):
                wrong.append(n)

    threads = [threading.Thread(target=work, args=(n,)) for n in batches]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not wrong


def test_wrong_observation_width_names_the_file(exported: Path) -> None:
    policy = SkillPolicy.load(exported / "skill_0.onnx")
    one_line_error(lambda: policy(np.zeros((4, 5), np.float32)), "skill_0.onnx",
                   "observations have 5 features", "takes 6 (x, y, vx")
    bundle = SkillPolicy.load(exported / "bundle.onnx")
    one_line_error(lambda: bundle(np.zeros((2, 6), np.float32)), "bundle.onnx", "skill index")
    one_line_error(lambda: bundle(np.zeros((2, 6), np.float32), np.array([0, 3])), "0..2")


def test_corrupted_bytes_are_a_clear_error(exported: Path, tmp_path: Path) -> None:
    folder = copy_export(exported, tmp_path / "onnx")
    path = folder / "skill_1.onnx"
    data = bytearray(path.read_bytes())
    data[10:40] = b"\xff" * 30
    path.write_bytes(bytes(data))
    one_line_error(lambda: SkillPolicy.load(path), "skill_1.onnx", "not a readable ONNX model")
    one_line_error(lambda: SkillSet.load(folder), "skill_1.onnx", "sha256 differs")
    path.write_bytes(b"")
    one_line_error(lambda: SkillPolicy.load(path), "skill_1.onnx", "not a readable ONNX model")


def test_missing_key_and_unknown_version_are_clear_errors(exported: Path, tmp_path: Path) -> None:
    folder = copy_export(exported, tmp_path / "onnx")
    rewrite(folder / "skill_0.onnx", set_prop("action.high", None))
    one_line_error(lambda: SkillSet.load(folder), "skill_0.onnx", "'action.high'", "missing")
    rewrite(folder / "skill_0.onnx", set_prop("npcskills.format_version", "99"))
    one_line_error(lambda: SkillPolicy.load(folder / "skill_0.onnx"), "skill_0.onnx",
                   "format version '99' is not supported")
    rewrite(folder / "skill_0.onnx", set_prop("npcskills.format_version", None))
    one_line_error(lambda: SkillPolicy.load(folder / "skill_0.onnx"), "not an npcskills asset")
    one_line_error(lambda: SkillSet.load(tmp_path), "no manifest.json")


def test_demo_cli_runs_the_runner_and_writes_a_small_gif(
    run_cli: Run, exported: Path, tmp_path: Path
) -> None:
    from PIL import Image

    gif = tmp_path / "skills.gif"
    code, out, err = run_cli("demo", str(exported), "--episodes", "1", "--gif", str(gif))
    assert code == 0, err
    assert "through onnxruntime" in out and "goal_reached" in out and "mean y" in out
    assert len(out.strip().splitlines()) == 2 + 3 + 1  # title, header, 3 skills, "wrote"
    assert 0 < gif.stat().st_size < 2 * 1024 * 1024
    with Image.open(gif) as image:
        total = 0
        for index in range(image.n_frames):
            image.seek(index)
            total += image.info["duration"]
    assert 0 < total <= 10_000


def test_demo_refusals_are_one_line_exit_2(run_cli: Run, exported: Path, tmp_path: Path) -> None:
    folder = copy_export(exported, tmp_path / "onnx")
    for name in ("skill_0.onnx", "skill_1.onnx", "skill_2.onnx", "bundle.onnx"):
        rewrite(folder / name, set_prop("env.name", ""))
    code, _, err = run_cli("demo", str(folder))
    assert code == 2 and "game's own data" in err and len(err.strip().splitlines()) == 1
    (folder / "skill_2.onnx").write_bytes(b"garbage")
    code, _, err = run_cli("demo", str(folder))
    assert code == 2 and "skill_2.onnx" in err and "sha256" in err


def test_demo_with_the_blocker(exported: Path) -> None:
    from npcskills.demo import format_table, run_demo

    report = run_demo(exported, episodes=1, blocked=True)
    assert report.blocked and len(report.rows) == 3 and "blocked" in format_table(report)


def _embed_loop() -> ModuleType:
    spec = importlib.util.spec_from_file_location("embed_loop", REPO / "demos" / "embed_loop.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_embed_loop_observations_and_physics_are_runner_envs() -> None:
    from npcskills.envs.runner import RunnerEnv

    loop = _embed_loop()
    envs = [RunnerEnv() for _ in range(3)]
    for seed, env in enumerate(envs):
        env.reset(seed=seed)
    crowd = loop.Crowd(np.array([env._body.position for env in envs]))  # one shared space
    rng = np.random.default_rng(0)
    for _ in range(120):  # random pushes, walls included
        actions = rng.uniform(-1.5, 1.5, (3, 2)).astype(np.float32)
        expected = np.stack([env.step(a)[0] for env, a in zip(envs, actions)])
        crowd.step(actions)
        assert np.array_equal(crowd.observe(), expected)


def test_embed_loop_runs_on_the_bundle(exported: Path) -> None:
    result = subprocess.run(
        [sys.executable, str(REPO / "demos" / "embed_loop.py"), str(exported), "--frames", "20"],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "100 NPCs, 3 skills, 20 frames: policy" in result.stdout
    assert "ms per frame" in result.stdout


def test_embed_loop_without_the_bundle_calls_each_skill(exported: Path, tmp_path: Path) -> None:
    """An export made without --bundle (what the README's line meets on a plain export)."""
    plain = copy_export(exported, tmp_path / "plain")
    (plain / "bundle.onnx").unlink()
    result = subprocess.run(
        [sys.executable, str(REPO / "demos" / "embed_loop.py"), str(plain), "--frames", "20"],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.splitlines()) == 1
    assert "no bundle.onnx" in result.stderr and "--bundle" in result.stderr
    assert "100 NPCs, 3 skills, 20 frames: policy" in result.stdout
    assert "3 onnxruntime calls" in result.stdout
    # the per-skill fallback acts as the bundle does, row by row
    loop = _embed_loop()
    with_bundle, _, _ = loop.load_policy(exported)
    per_skill, count, _ = loop.load_policy(plain)
    obs = loop.Crowd(loop.start_positions(30, np.random.default_rng(1))).observe()
    skills = np.arange(30, dtype=np.int64) % count
    np.testing.assert_allclose(per_skill(obs, skills), with_bundle(obs, skills), atol=1e-6)


def test_embed_loop_on_a_folder_without_models_is_one_line_exit_2(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, str(REPO / "demos" / "embed_loop.py"), str(tmp_path)],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "--bundle" in lines[0]


# -- issue 27: the controllers' NPC indices and observation names -----------------------------
def test_controller_refuses_negative_fractional_and_out_of_range_npcs(exported: Path) -> None:
    """`reset([-1])` reset the last NPC and `reset([0.5])` NPC 0, silently: numpy's index
    rules, not an NPC's number. Each is a UserError now."""
    policy = SkillSet.load(exported)[0]
    names = policy.frame_names
    control = policy.controller(npcs=3)
    rng = np.random.default_rng(0)
    frames = rng.normal(size=(3, len(names))).astype(np.float32)
    for bad, words in (([-1], "must be in 0..2, got -1"), ([3], "must be in 0..2, got 3"),
                       ([0.5], "must be integers, got float64"),
                       (np.array([True]), "must be integers, got bool")):
        with pytest.raises(UserError, match=re.escape(words)):
            control.reset(bad)
        with pytest.raises(UserError, match=re.escape(words)):
            control(frames[:1], npcs=bad)
    with pytest.raises(UserError, match="NPC 1 is listed twice in one call"):
        control(frames[:2], npcs=[1, 1])
    for npcs in (-1, 2.5, True, 10**9):
        with pytest.raises(UserError, match="npcs must be an integer from 0 to 1000000"):
            policy.controller(npcs=npcs)  # type: ignore[arg-type]
    control(frames)
    control.reset([2])  # valid ones pass (what a reset does: tests/test_policy_inputs.py)
    control.reset(np.array([], dtype=np.int64))
    assert control(frames[[2, 0]], npcs=[2, 0]).shape == (2, policy.act_dim)


def test_controller_refuses_duplicate_observation_names(exported: Path) -> None:
    policy = SkillSet.load(exported)[0]
    names = list(policy.frame_names)
    with pytest.raises(UserError, match=f"observation_names names {names[0]!r} twice"):
        policy.controller(npcs=1, observation_names=[*names, names[0]])
    policy.controller(npcs=1, observation_names=[*names, "extra"])  # more columns are fine
