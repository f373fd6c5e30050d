"""Issues 9 and 27's bad, extreme and hostile inputs, as a table (tests/fuzz_inputs.py).

Every row runs the real entry point (``npcskills.cli.main``, which maps each expected
failure to its exit status) in-process through click's ``CliRunner``, so the table costs
seconds; a row marked slow runs in a subprocess, since on the old code it crashed the
interpreter, and so does a row with a ``timeout`` (the old code never finished it). A
failure row must give exactly one line on stderr and no traceback.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from npcskills.cli import main
from npcskills.config.bounds import BOUNDS

sys.path.insert(0, str(Path(__file__).parent))
from fuzz_inputs import CASES, Case, make_inputs  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("fuzz")
    make_inputs(folder)
    return folder


@click.command(context_settings={"ignore_unknown_options": True, "help_option_names": []})
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
def _entry(args: tuple[str, ...]) -> None:
    """The console entry point with ``args`` as its command line."""
    sys.argv = ["npcskills", *args]
    main()


def _run(case: Case, folder: Path) -> tuple[int, str, str]:
    args = [a.replace("{dir}", str(folder)) for a in case.args]
    run_dir = folder / "run"
    if run_dir.exists():
        import shutil

        shutil.rmtree(run_dir)
    if case.slow or case.timeout:
        try:
            done = subprocess.run(
                [sys.executable, "-c", "from npcskills.cli import main; main()", *args],
                capture_output=True, text=True, timeout=case.timeout or 300,
            )
        except subprocess.TimeoutExpired:
            pytest.fail(f"{case.name}: still running after {case.timeout or 300} s")
        return done.returncode, done.stdout, done.stderr
    old_argv = sys.argv
    try:
        result = CliRunner().invoke(_entry, args, catch_exceptions=False)
    finally:
        sys.argv = old_argv
    return result.exit_code, result.stdout, result.stderr


def _check(case: Case, folder: Path) -> None:
    code, out, err = _run(case, folder)
    assert "Traceback" not in err, err
    if case.code == 0:
        text = out
    else:
        text = err
    first = text.strip().splitlines()[0] if text.strip() else ""
    assert code == case.code, f"{case.name}: exit {code}, {first!r}\n{err}"
    if case.code == 2:
        assert len(err.strip().splitlines()) == 1, err
        assert first.startswith("error: "), first
    for word in case.words:
        assert word in first, f"{case.name}: {word!r} not in {first!r}"


@pytest.mark.parametrize("case", [c for c in CASES if not c.slow], ids=lambda c: c.name)
def test_input(case: Case, inputs: Path) -> None:
    _check(case, inputs)


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in CASES if c.slow], ids=lambda c: c.name)
def test_input_in_a_subprocess(case: Case, inputs: Path) -> None:
    _check(case, inputs)


@pytest.mark.parametrize("key", [k for k, b in BOUNDS.items() if b.numeric])
def test_every_numeric_bound_is_enforced_at_its_edges(key: str, inputs: Path) -> None:
    """The edges of each bound in the table are accepted or refused as the words say, and
    NaN and inf are refused everywhere."""
    from npcskills.config.loading import config_from_dict, load_config, to_dict
    from npcskills.errors import UserError

    base = to_dict(load_config(inputs / "cfg.yaml"))
    if key == "experimental.policy_selection_episodes":  # rollouts need a character
        base["character"] = "runner"
    if key == "experimental.imitation_weight":  # doi's alone (bounds.validate refuses others)
        base["algorithm"] = "doi"
    layers = ("networks.hidden", "networks.policy_hidden")
    bound = BOUNDS[key]
    is_int = isinstance(_get(base, key), int) or key in layers
    step = 1 if is_int else 1e-6
    cases: list[tuple[float, bool]] = []
    edges = ((bound.low, bound.low_open, -1), (bound.high, bound.high_open, 1))
    for edge, is_open, outward in edges:
        if edge is not None:
            cases += [(edge, not is_open), (edge + outward * step, False),
                      (edge - outward * step, True)]
    if not is_int:
        cases += [(float("nan"), False), (float("inf"), False)]
    for value, ok in cases:
        v = int(value) if is_int else value
        raw = _set(base, key, [v] if key in layers else v)
        if ok:
            config_from_dict(raw)
        else:
            with pytest.raises(UserError, match=f"'{key}' must be"):
                config_from_dict(raw)


def _get(raw: dict, dotted: str) -> object:
    for part in dotted.split("."):
        raw = raw[part]
    return raw


def _set(raw: dict, dotted: str, value: object) -> dict:
    import copy

    out = copy.deepcopy(raw)
    node = out
    *parents, last = dotted.split(".")
    for part in parents:
        node = node[part]
    node[last] = value
    return out


def test_the_docs_hold_the_bounds_table() -> None:
    """docs/config.md's tables are the ones that validation uses (generated from them)."""
    text = (REPO / "docs" / "config.md").read_text()
    for key, bound in BOUNDS.items():
        assert f"| `{key}` |" in text and bound.why.replace("|", "\\|") in text, key


def test_a_run_from_files_is_named_by_its_dataset_not_none(inputs: Path) -> None:
    args = (*_train_args(inputs), "--set", "data.dataset={dir}/game.npz")
    code, out, err = _run(Case("files", args, 0, ()), inputs)
    assert code == 0, err
    line = out.splitlines()[1]
    assert "None" not in line and "on the dataset game.npz:" in line, line


def test_unknown_trace_columns_warn_once_and_unused_features_are_logged(inputs: Path) -> None:
    args = (*_train_args(inputs), "--set", "data.traces={dir}/extra.csv")
    code, _, err = _run(Case("extra", args, 0, ()), inputs)
    assert code == 0, err
    # the traces' warnings (the closing ones on what the skills clone are not the point)
    warnings = [line for line in err.splitlines()
                if line.startswith("warning:") and "extra.csv" in line]
    assert len(warnings) == 1 and "health" in warnings[0] and "left out" in warnings[0]
    log = (inputs / "run" / "train.log").read_text()
    unused = [line for line in log.splitlines() if "not used by features.expert" in line]
    assert len(unused) == 1 and "x, y, vy, goal_dy" in unused[0]


def test_spreadsheet_csv_reads_as_the_plain_one(inputs: Path) -> None:
    from npcskills.data.traces import ExpertTraces

    plain = ExpertTraces.load(inputs / "t.npz")
    for name in ("bom.csv", "blank.csv", "upper.csv", "t_ok.csv"):
        traces = ExpertTraces.load(inputs / name)
        assert traces.observations.shape == plain.observations.shape, name
        assert (traces.episode_ids == plain.episode_ids).all(), name
        assert abs(traces.observations - plain.observations).max() < 1e-6, name
    assert ExpertTraces.load(inputs / "t_ok.csv").control_dt == pytest.approx(0.05)
    assert ExpertTraces.load(inputs / "bom.csv").control_dt is None


def test_validate_json_carries_the_figures(inputs: Path) -> None:
    import json

    code, out, err = _run(Case("json", ("validate", "{dir}/cfg.yaml", "--json"), 0, ()), inputs)
    assert code == 0, err
    report = json.loads(out)
    figures = report["figures"]
    assert 0 <= figures["expert_vs_offline_accuracy_held_out"] <= 1
    assert figures["offline_kl_to_expert"] >= 0
    assert figures["held_out_rows"]["offline"] > 0 and figures["held_out_rows"]["expert"] > 0
    assert any("not a bound above which epsilon is slack" in f["message"]
               for f in report["findings"])


def _train_args(folder: Path) -> tuple[str, ...]:
    return ("train", "{dir}/cfg.yaml", "--out", "{dir}/run", "--quiet")
