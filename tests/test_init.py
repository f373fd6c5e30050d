"""``npcskills init``: the starter config matches the config dataclasses and trains as is."""

from __future__ import annotations

import dataclasses
import json
import re
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from npcskills.config.loading import config_from_dict, load_config, to_dict
from npcskills.config.reference import field_docs, markdown
from npcskills.config.schema import SECTIONS, TrainConfig
from npcskills.config.starter import BOUNDS, COLLECTION_KEYS, CUSTOM, STARTER_NAMES, starter_config
from npcskills.errors import UserError

Run = Callable[..., tuple[int, str, str]]
REPO = Path(__file__).resolve().parent.parent

TINY_SET = [
    "skills=2",
    "data.episodes=8",
    "data.expert_episodes=2",
    "networks.hidden=[16]",
    "networks.policy_hidden=[16]",
    "optimiser.batch_size=128",
    "ratios.discriminator_steps=10",
    "ratios.expert_value_steps=10",
    "loop.skill_init_steps=5",
    "loop.outer_iterations=2",
    "loop.value_steps=5",
    "loop.skill_steps=5",
    "extraction.steps=10",
]


def section_classes() -> dict[str, type]:
    hints = typing.get_type_hints(TrainConfig)
    return {name: hints[name] for name in SECTIONS}


def dotted_fields() -> list[str]:
    names = []
    sections = section_classes()
    for f in dataclasses.fields(TrainConfig):
        if f.name in sections:
            names += [f"{f.name}.{g.name}" for g in dataclasses.fields(sections[f.name])]
        else:
            names.append(f.name)
    return names


def test_every_config_key_has_a_meaning_and_a_bound() -> None:
    assert set(BOUNDS) == set(dotted_fields())
    for cls in (TrainConfig, *section_classes().values()):
        docs = field_docs(cls)
        assert {f.name for f in dataclasses.fields(cls)} == set(docs), cls
        assert all(len(text) > 10 for text in docs.values())
        assert cls.__doc__ and len(cls.__doc__) > 10  # each section says what it is


def test_the_config_reference_is_generated_from_the_schema() -> None:
    """docs/config.md is markdown() (regenerate: python -m npcskills.config.reference)."""
    assert (REPO / "docs" / "config.md").read_text() == markdown()


def _set(raw: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    raw = json.loads(json.dumps(raw))
    node = raw
    *parents, last = dotted.split(".")
    for part in parents:
        node = node[part]
    node[last] = value
    return raw


NUMERIC = re.compile(r"^(>=|>) (-?[\d.]+)|^in ([(\[])(-?[\d.]+), (-?[\d.]+)([)\]])")


@pytest.mark.parametrize("key", [k for k, v in BOUNDS.items() if NUMERIC.match(v)])
def test_numeric_bounds_in_words_are_what_validate_enforces(key: str) -> None:
    """Each ">= a", "> a", "in (a, b]" bound: the edge is accepted or refused as written."""
    base = to_dict(starter_config("runner"))
    match = NUMERIC.match(BOUNDS[key])
    assert match is not None
    is_int = isinstance(_get(base, key), int)
    step = 1 if is_int else 1e-6
    cases: list[tuple[float, bool]] = []
    if match.group(1):
        edge = float(match.group(2))
        cases += [(edge, match.group(1) == ">="), (edge - step, False), (edge + step, True)]
    else:
        low, high = float(match.group(4)), float(match.group(5))
        cases += [(low, match.group(3) == "["), (high, match.group(6) == "]")]
        cases += [(low + step, True), (high - step, True), (low - step, False)]
    for value, ok in cases:
        raw = _set(base, key, int(value) if is_int else value)
        if ok:
            config_from_dict(raw)
        else:
            with pytest.raises(UserError, match=re.escape(key.split(".")[-1])):
                config_from_dict(raw)


def _get(raw: dict[str, Any], dotted: str) -> Any:
    for part in dotted.split("."):
        raw = raw[part]
    return raw


@pytest.mark.parametrize("name", STARTER_NAMES)
def test_the_written_file_loads_to_the_starter_config(
    run_cli: Run, tmp_path: Path, name: str
) -> None:
    out = tmp_path / "sub" / "demo.yaml"
    code, stdout, err = run_cli("init", name, "-o", str(out))
    assert code == 0, err
    assert f"npcskills train {out}" in stdout
    text = out.read_text()
    raw = yaml.safe_load(text)
    written = {f"{s}.{k}" if s in SECTIONS else s for s in raw
               for k in (raw[s] if s in SECTIONS else [None])}
    expected = set(dotted_fields())
    if name == CUSTOM:
        expected -= {f"data.{k}" for k in COLLECTION_KEYS}
    assert written == expected  # every key a user may touch is in the file
    for key in written:  # and each is commented with its bound
        assert f"Bound: {BOUNDS[key]}" in " ".join(text.replace("# ", "").split())
    config = load_config(out)
    wanted = starter_config(name)
    if name == CUSTOM:
        assert config.character is None
        assert config.data.dataset == str(tmp_path / "sub" / "dataset.npz")
        wanted.data.dataset, wanted.data.traces = config.data.dataset, config.data.traces
    assert to_dict(config) == to_dict(wanted)
    assert not list(out.parent.glob(".*"))  # written atomically: no temporary left


@pytest.mark.parametrize("name", ["runner", "walker", "quadruped"])
def test_a_character_starter_is_its_demo(run_cli: Run, tmp_path: Path, name: str) -> None:
    out = tmp_path / f"{name}.yaml"
    assert run_cli("init", name, "-o", str(out))[0] == 0
    assert to_dict(load_config(out)) == to_dict(load_config(REPO / "demos" / f"{name}.yaml"))


def test_init_refuses_to_overwrite_without_force(run_cli: Run, tmp_path: Path) -> None:
    out = tmp_path / "demo.yaml"
    out.write_text("mine")
    code, _, err = run_cli("init", "-o", str(out))
    assert code == 2 and out.read_text() == "mine"
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "--force" in lines[0]
    code, _, err = run_cli("init", "walker", "-o", str(out), "--force")
    assert code == 0, err
    assert load_config(out).character == "walker"


def test_an_unknown_starter_is_a_one_line_error(run_cli: Run, tmp_path: Path) -> None:
    code, _, err = run_cli("init", "dragon", "-o", str(tmp_path / "d.yaml"))
    assert code == 2 and err.count("\n") == 1 and "custom" in err
    assert not (tmp_path / "d.yaml").exists()


def test_the_runner_starter_trains(run_cli: Run, tmp_path: Path) -> None:
    config = tmp_path / "demo.yaml"
    assert run_cli("init", "-o", str(config))[0] == 0
    sets = [a for s in [*TINY_SET, f"data.cache_dir={tmp_path / 'cache'}"] for a in ("--set", s)]
    code, out, err = run_cli("train", str(config), "--out", str(tmp_path / "run"), *sets, "--quiet")
    assert code == 0, err
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["env"] == "runner"
    assert summary["skills"] == 2


def test_the_custom_starter_trains_on_files_beside_it(run_cli: Run, tmp_path: Path) -> None:
    """The custom starter's own hint: collect built-in data next to it, then train."""
    config = tmp_path / "game.yaml"
    assert run_cli("init", "custom", "-o", str(config))[0] == 0
    for args in (
        ["-o", str(tmp_path / "dataset.npz"), "--episodes", "8"],
        ["-o", str(tmp_path / "traces.npz"), "--behaviour", "expert", "--state-only",
         "--episodes", "2"],
    ):
        assert run_cli("collect", "runner", *args, "--quiet")[0] == 0
    sets = [a for s in TINY_SET if not s.startswith("data.") for a in ("--set", s)]
    code, _, err = run_cli("train", str(config), "--out", str(tmp_path / "run"), *sets, "--quiet")
    assert code == 0, err
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["skills"] == 2
