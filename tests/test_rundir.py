"""The run directory has one owner (:mod:`npcskills.rundir`), and the seams where the next
algorithm, flavor and character go hold: each recipe of docs/architecture.md, followed."""

from __future__ import annotations

import builtins
import dataclasses
import inspect
import io
import json
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from test_training import write_config

from npcskills import rundir
from npcskills.errors import UserError

Run = Callable[..., tuple[int, str, str]]
OWNED = {rundir.POLICIES, rundir.SUMMARY, rundir.CHECKPOINT, rundir.RATIOS}
REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from npcskills.train.lifecycle import train

    root = tmp_path_factory.mktemp("rundir")
    config = write_config(root / "c.yaml", root / "cache", policy_steps=60)
    return train(config, out=root / "run", quiet=True).run_dir


@contextmanager
def file_openers() -> Iterator[list[tuple[str, str]]]:
    """Record (file name, npcskills module) for every open of a run directory's own files:
    the module is the innermost npcskills frame that led to the open (torch.load's and
    pathlib's own frames are skipped), fileio's openers and writers and the untrusted-file
    reader count as their caller."""
    seen: list[tuple[str, str]] = []
    real_open, real_io_open, real_os_open = builtins.open, io.open, os.open

    def who() -> str:
        for frame in inspect.stack()[2:]:
            module = frame.frame.f_globals.get("__name__", "")
            if module.startswith("npcskills") and module not in (
                    "npcskills.fileio", "npcskills.untrusted"):
                return str(module)
        return "?"

    def spy(real: Any) -> Any:
        def opener(file: Any, *args: Any, **kwargs: Any) -> Any:
            if isinstance(file, (str, Path)) and Path(file).name in OWNED:
                seen.append((Path(file).name, who()))
            return real(file, *args, **kwargs)

        return opener

    builtins.open, io.open, os.open = spy(real_open), spy(real_io_open), spy(real_os_open)
    try:
        yield seen
    finally:
        builtins.open, io.open, os.open = real_open, real_io_open, real_os_open


def test_only_rundir_opens_the_run_files_in_export_eval_and_report(
    run_dir: Path, tmp_path: Path
) -> None:
    from npcskills.exporters.onnx import export

    from npcskills.evaluate.command import run_eval
    from npcskills.evaluate.report import write_report

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    with file_openers() as seen:
        export(run, tmp_path / "onnx")
        run_eval(run, episodes=2, seed=0, baseline=None, blocked=False)
        write_report(run)
    names = {name for name, _ in seen}
    assert {rundir.POLICIES, rundir.SUMMARY, rundir.RATIOS} <= names  # the spy sees them
    assert {module for _, module in seen} == {"npcskills.rundir"}, seen


def test_no_working_note_in_the_project() -> None:
    """The algorithm note beside the project is not part of it: no copy of it, and no file
    citing it (docs/method.md is the project's account). Its name is assembled here so that
    this test does not cite it either."""
    note = "ALGORITHM" + ".md"
    tracked = [p for p in REPO.rglob("*") if ".venv" not in p.parts and ".git" not in p.parts
               and p.is_file() and p.suffix in (".py", ".md", ".yaml", ".toml", "")]
    assert not [p for p in tracked if p.name == note]
    citing = [str(p.relative_to(REPO)) for p in tracked if note in p.read_text(errors="ignore")]
    assert citing == []


def test_export_needs_no_dataset_and_its_bytes_do_not_change(
    run_dir: Path, tmp_path: Path
) -> None:
    from npcskills.exporters.onnx import export

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    before = export(run, tmp_path / "before", bundle=True)
    dataset = Path(rundir.read_summary(run)["data"]["dataset"])
    moved = tmp_path / "gone.npz"
    shutil.move(dataset, moved)  # the cached dataset, shared with other tests: put it back
    try:
        after = export(run, tmp_path / "after", bundle=True)
    finally:
        shutil.move(moved, dataset)
    assert [f["file"] for f in after.files] == [f["file"] for f in before.files]
    for entry in before.files:
        name = entry["file"]
        assert (tmp_path / "after" / name).read_bytes() == (tmp_path / "before" / name).read_bytes()
    assert (tmp_path / "after" / "manifest.json").read_bytes() == (
        tmp_path / "before" / "manifest.json"
    ).read_bytes()


def test_old_run_directories_fail_in_one_line(run_dir: Path, tmp_path: Path, run_cli: Run) -> None:
    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    payload = torch.load(old / rundir.POLICIES, weights_only=True)
    for key in ("run_format", "parity_observations", "data_low", "data_high"):
        del payload[key]  # what the previous code wrote
    torch.save(payload, old / rundir.POLICIES)
    for args in (["export", "--run", str(old), "--format", "onnx"], ["eval", str(old)]):
        code, _, err = run_cli(*args)
        assert code == 2, err
        assert "made by an earlier npcskills" in err and len(err.strip().splitlines()) == 1


def test_runs_from_before_policy_inputs_read_every_feature_one_frame(
    run_dir: Path, tmp_path: Path
) -> None:
    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    payload = torch.load(old / rundir.POLICIES, weights_only=True)
    del payload["policy_features"], payload["history"]  # what the previous code wrote
    torch.save(payload, old / rundir.POLICIES)
    saved = rundir.load_completed(old).policies
    assert saved.policy_features == saved.observation_names and saved.history == 1
    assert saved.input_dim == saved.obs_dim


def test_saved_policies_check_themselves(run_dir: Path) -> None:
    saved = rundir.load_completed(run_dir).policies
    with pytest.raises(UserError, match="obs_mean has shape"):
        dataclasses.replace(saved, obs_mean=np.zeros(3, np.float32))
    with pytest.raises(ValueError):
        saved.obs_std[0] = 5.0  # read-only
    wrong = dataclasses.replace(saved, hidden=(7,))
    with pytest.raises(UserError, match="policy weights do not fit"):
        wrong.network()
    high = np.array(saved.data_high)
    high[1] = np.inf  # the parity gate's in-range box would be unbounded
    with pytest.raises(UserError, match="data_high holds non-finite values"):
        dataclasses.replace(saved, data_high=high)
    with pytest.raises(UserError, match="data_low is above data_high"):
        dataclasses.replace(saved, data_low=np.array(saved.data_high) + 1)


def test_the_network_describes_its_own_layers() -> None:
    from npcskills.networks import TanhGaussianPolicies

    net = TanhGaussianPolicies(3, 5, 2, [8, 4])
    layers = net.mean_layers()
    assert [tuple(w.shape) for w, _ in layers] == [(3, 5, 8), (3, 8, 4), (3, 4, 2)]
    assert [tuple(b.shape) for _, b in layers] == [(3, 8), (3, 4), (3, 2)]
    x = torch.randn(3, 6, 5)
    h = x
    for i, (w, b) in enumerate(layers):
        h = torch.baddbmm(b[:, None, :], h, w)
        h = h.relu() if i < len(layers) - 1 else h
    mean, _ = net.distribution(x)
    assert torch.allclose(h, mean, atol=1e-6)


# -- the recipes of docs/architecture.md ----------------------------------------------------
def test_recipe_add_a_flavor(
    run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Adding a flavor is one record in npcskills/flavors.py (1 file): export and run it."""
    from npcskills.exporters.onnx import export

    from npcskills import flavors
    from npcskills.runtime import SkillPolicy

    record = flavors.Flavor(
        name="toy",
        description="a toy engine: state -> move in [-1, 1], plus a constant",
        obs_input="state",
        action_output="move",
        action_space="unit",
        batch_axis="n",
        default_opset=17,
        outputs=(flavors.Output("move", "action"), flavors.Output("api", "constant", 7.0)),
    )
    monkeypatch.setitem(flavors.FLAVORS, "toy", record)
    result = export(run_dir, tmp_path / "toy", flavor="toy")
    assert result.opset == 17
    native = export(run_dir, tmp_path / "native")
    obs = rundir.load_completed(run_dir).policies.parity_observations[:50]
    toy = SkillPolicy.load(tmp_path / "toy" / "skill_1.onnx")
    assert toy.flavor == "toy"
    got = toy(obs)  # the runtime scales [-1, 1] back to the bounds
    want = SkillPolicy.load(native.out / "skill_1.onnx")(obs)
    assert np.abs(got - want).max() <= 1e-5
    names = [o.name for o in toy.session.get_outputs()]
    assert names == ["move", "api"]
    assert toy.session.run(["api"], {"state": obs})[0].tolist() == [7.0]


def test_recipe_add_an_algorithm(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Adding an algorithm is one record in npcskills/algorithms.py (1 file; step
    functions in trainer.py only if it needs new ones): a record that reuses the phases
    trains, reports its fixed weight and schedules exactly its steps."""
    from npcskills import algorithms
    from npcskills.train.lifecycle import train

    record = algorithms.Algorithm(
        name="halfway",
        description="every skill the SMODICE expert's ratios at weight 1/2, no loop",
        member_per_skill=False,
        imitation_weight=0.5,
        kl_reference="expert",
        skill_ratios="expert",
        phases=("discriminator", "expert_value", "policy"),
    )
    monkeypatch.setitem(algorithms.ALGORITHMS, "halfway", record)
    config = write_config(tmp_path / "c.yaml", tmp_path / "cache", algorithm="halfway")
    summary = train(config, out=tmp_path / "run", quiet=True).summary
    assert summary["algorithm"] == "halfway"
    assert summary["imitation_weights"] == [0.5, 0.5, 0.5]
    assert summary["kl_estimates"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)  # eta_z = eta_E
    assert rundir.read_metrics(tmp_path / "run") == []  # no loop iterations


class WarmStart:
    """A new phase for the recipe (docs/architecture.md, "Add a phase"): ``steps`` steps of
    behaviour cloning with uniform weights before the weighted one, so each skill's policy
    starts from a clone of all the data."""

    name = "warm_start"

    def __init__(self, ctx: Any, steps: int) -> None:
        self.ctx, self.steps = ctx, steps

    def total(self) -> int:
        return self.steps

    def done(self, state: Any) -> int:
        return int(state.step)

    def pending(self, state: Any) -> bool:
        return bool(state.step < self.steps)

    def step(self, state: Any) -> float:
        ctx = self.ctx
        idx = ctx.sample.indices(ctx.config.skills, ctx.data.n)  # [Z, B]
        log_prob = state.networks.policies.log_prob(ctx.data.policy.of(idx),
                                                    ctx.data.unit_actions.gather(idx))
        loss = -log_prob.mean(dim=1).sum()
        state.apply("policies", loss, ctx.config.optimiser.lr)
        return float(loss.detach()) / ctx.config.skills

    def after_step(self, state: Any) -> None:
        pass

    def finish(self, state: Any) -> bool:
        return True


def test_recipe_add_a_phase(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Adding a phase is 3 files: the class (here, WarmStart), its name in algorithms.PHASES
    and in an algorithm's phases, and its builder in trainer.PHASE_TYPES. The loop runs it in
    its place, the schedule counts it, and a run stopped in it resumes exactly."""
    import npcskills.algorithms as algorithms
    from npcskills.config.loading import load_config
    from npcskills.train import trainer as trainer_module
    from npcskills.train.data import prepare
    from npcskills.train.trainer import SkillTrainer

    phases = ("discriminator", "expert_value", "skill_init", "loop", "warm_start", "policy")
    monkeypatch.setattr(algorithms, "PHASES", phases)
    monkeypatch.setitem(trainer_module.PHASE_TYPES, "warm_start",
                        lambda ctx, _: WarmStart(ctx, 7))
    doi = algorithms.ALGORITHMS["doi"]
    monkeypatch.setitem(algorithms.ALGORITHMS, "doi-warm",
                        dataclasses.replace(doi, name="doi-warm", phases=phases))
    config = load_config(write_config(tmp_path / "c.yaml", tmp_path / "cache",
                                      algorithm="doi-warm"))
    data = prepare(config, [])
    seen: list[str] = []
    straight = SkillTrainer(config, data)
    assert straight.run(on_step=lambda r: seen.append(r.phase))
    assert seen.count("warm_start") == 7 and seen.index("warm_start") > seen.index("loop")
    assert seen.index("policy") > seen.index("warm_start")
    plain = config_with(config, algorithm="doi")
    assert straight.progress().total_steps == SkillTrainer(plain, data).total_steps() + 7
    first = SkillTrainer(config, data)  # stopped in the new phase, resumed from its state
    first.run(should_stop=lambda: first.progress().phase == "warm_start"
              and first.progress().step == 3)
    resumed = SkillTrainer(config, data)
    resumed.load_state_dict(first.state_dict())
    assert resumed.run()
    want = straight.outcome().policies.state_dict()
    assert all(torch.equal(v, resumed.outcome().policies.state_dict()[k]) for k, v in want.items())


def config_with(config: Any, **changes: Any) -> Any:
    return dataclasses.replace(config, **changes)


def test_total_steps_and_steps_done_walk_the_same_phases(tmp_path: Path) -> None:
    from golden.make import FIXTURES

    from npcskills.config.loading import config_from_dict
    from npcskills.train.data import prepare
    from npcskills.train.trainer import SkillTrainer

    data = {"dataset": str(FIXTURES / "golden-runner.npz"),
            "traces": str(FIXTURES / "golden-runner-traces.npz")}
    seen = {}
    for name in ("doi", "smodice", "bc"):
        config = config_from_dict({"algorithm": name, "character": "runner", "data": data,
                                   "loop": {"outer_iterations": 2, "value_steps": 3,
                                            "skill_steps": 2}})
        trainer = SkillTrainer(config, prepare(config, []))
        # stopped at the policy phase's start: every earlier phase is done
        trainer.run(should_stop=lambda t=trainer: t.progress().phase == "policy")
        where = trainer.progress()
        seen[name] = (where.total_steps, where.steps_done)
    c = config_from_dict({"character": "runner"})
    phase0 = c.ratios.discriminator_steps + c.ratios.expert_value_steps
    assert seen["bc"] == seen["smodice"] == (phase0 + c.extraction.steps, phase0)
    loop = c.loop.skill_init_steps + 2 * (3 + 2)
    assert seen["doi"] == (phase0 + loop + c.extraction.steps, phase0 + loop)


def test_errors_carry_their_exit_codes() -> None:
    from npcskills import errors

    assert errors.UserError("x").exit_code == 2
    assert errors.Diverged("x").exit_code == 1 and errors.ParityError("x").exit_code == 1
    assert errors.Interrupted(Path("r")).exit_code == 130
    assert issubclass(errors.UserError, errors.NpcskillsError)


def test_cli_flavor_choices_come_from_the_records(run_cli: Run) -> None:
    from npcskills.flavors import FLAVORS

    code, out, _ = run_cli("export", "--help")
    assert code == 0
    flat = " ".join(out.split())
    for name, record in FLAVORS.items():
        assert name in flat and " ".join(record.description.split()) in flat


def test_summary_json_is_read_with_checks(run_dir: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    (run / rundir.SUMMARY).write_text(json.dumps({"status": "running"}))
    with pytest.raises(UserError, match="not 'completed'"):
        rundir.load_completed(run)
    (run / rundir.SUMMARY).write_text("[1, 2")
    with pytest.raises(UserError, match="not valid JSON"):
        rundir.read_summary(run)
