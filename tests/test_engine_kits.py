"""Engine kits (exporters/engine_kit.py) and the cross-runtime benchmark.

The Unity kit's C# Agent is compiled with Mono's ``mcs`` against stubs of the ML-Agents
types it uses (tests/engine_stubs/MLAgentsStubs.cs, ML-Agents 3.0's signatures) and run:
a probe subclass returns each feature's position in ``obs.names``, so the order
``CollectObservations`` adds them in is read back, and the action scaling is checked on
bounds other than [-1, 1]. The Godot kit is parsed with gdtoolkit's GDScript parser. The
compile tests skip only when ``mcs``/``mono`` (Debian's ``mono-mcs``) are missing;
``.ci/run`` installs them.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import pytest
from npcskills.exporters.engine_kit import (
    FRAME_NAMES_KEY,
    HISTORY_KEY,
    engine_timing,
    identifiers,
    kit_files,
)
from npcskills.exporters.onnx import export
from test_training import write_config

from npcskills.errors import UserError

STUBS = Path(__file__).parent / "engine_stubs" / "MLAgentsStubs.cs"
REPO = Path(__file__).resolve().parent.parent
needs_mono = pytest.mark.skipif(
    shutil.which("mcs") is None or shutil.which("mono") is None,
    reason="Mono's mcs/mono are not installed (Debian: apt-get install mono-mcs; .ci/run does)",
)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One tiny runner run (3 skills) for the module."""
    from npcskills.train.lifecycle import train

    root = tmp_path_factory.mktemp("kit_run")
    return train(write_config(root / "c.yaml", root / "cache"), out=root / "run",
                 quiet=True).run_dir


@pytest.fixture(scope="module")
def exports(run_dir: Path) -> dict[str, Path]:
    return {flavor: export(run_dir, run_dir / f"kit-{flavor}", flavor=flavor).out
            for flavor in ("native", "mlagents", "godot")}


def asset_metadata(path: Path) -> dict[str, str]:
    return {p.key: p.value for p in onnx.load(str(path)).metadata_props}


def frame_names(meta: dict[str, str]) -> list[str]:
    """One frame's features: obs.names, or obs.frame_names where frames are stacked."""
    return list(json.loads(meta.get(FRAME_NAMES_KEY, meta["obs.names"])))


def synthetic(**changes: Any) -> dict[str, str]:
    """Metadata of a made-up asset: awkward names, bounds other than [-1, 1]."""
    meta = {
        "model.flavor": "mlagents", "env.name": "", "env.id": "", "train.run_id": "r1",
        "obs.names": json.dumps(['hip "angle"', "a_b", "a-b", "2nd", "x/y", "MaxStep"]),
        "obs.dim": "6", "action.names": json.dumps(["thrust", "steer angle"]),
        "action.low": json.dumps([0.0, -2.0]), "action.high": json.dumps([10.0, 2.0]),
        "control.dt": "0.02",
    }
    meta.update(changes)
    return meta


# -- the kits an export writes ---------------------------------------------------------------
def test_every_flavor_writes_its_kit_listed_in_the_manifest(exports: dict[str, Path]) -> None:
    expected = {
        "native": {"INTEGRATION.md"},
        "mlagents": {"unity/INTEGRATION.md", "unity/RunnerSkillAgent.cs"},
        "godot": {"godot/INTEGRATION.md", "godot/npc_sync.gd",
                  "godot/runner_skill_controller.gd"},
    }
    import hashlib

    for flavor, folder in exports.items():
        manifest = json.loads((folder / "manifest.json").read_text())
        listed = {e["file"]: e["sha256"] for e in manifest["kit"]}
        assert set(listed) == expected[flavor]
        for name, digest in listed.items():
            assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == digest
        # the runtime still loads the export (the kit is not among its model files)
        from npcskills.runtime import SkillSet

        assert len(SkillSet.load(folder)) == 3


def cs_string_array(source: str, field: str) -> list[str]:
    """The string literals of ``static readonly string[] FIELD = { ... };``."""
    body = re.search(rf"string\[\] {field} = \{{(.*?)\}};", source, re.S)
    assert body, field
    return [json.loads(s) for s in re.findall(r'"(?:[^"\\]|\\.)*"', body.group(1))]


def test_unity_template_lists_the_assets_features_in_order(exports: dict[str, Path]) -> None:
    folder = exports["mlagents"]
    meta = asset_metadata(folder / "skill_0.onnx")
    names = frame_names(meta)
    source = (folder / "unity" / "RunnerSkillAgent.cs").read_text()
    assert cs_string_array(source, "ObservationNames") == names
    assert cs_string_array(source, "ActionNames") == json.loads(meta["action.names"])
    collect = re.search(r"CollectObservations\(VectorSensor sensor\)\s*\{(.*?)\}", source, re.S)
    assert collect
    calls = re.findall(r"sensor\.AddObservation\((\w+)\(\)\);", collect.group(1))
    assert calls == identifiers(names, "pascal", "Observe")


def test_godot_template_parses_and_lists_the_assets_features_in_order(
    exports: dict[str, Path],
) -> None:
    from gdtoolkit.parser import parser

    folder = exports["godot"]
    meta = asset_metadata(folder / "skill_0.onnx")
    names, actions = frame_names(meta), json.loads(meta["action.names"])
    source = (folder / "godot" / "runner_skill_controller.gd").read_text()
    parser.parse(source)  # raises on a GDScript syntax error
    parser.parse((folder / "godot" / "npc_sync.gd").read_text())
    consts = re.search(r"const OBS_NAMES := (\[.*\])", source)
    assert consts and json.loads(consts.group(1)) == names
    get_obs = re.search(r"func get_obs\(\) -> Dictionary:\n\tvar current := \[(.*?)\n\t\]",
                        source, re.S)
    assert get_obs
    assert re.findall(r"(\w+)\(\),", get_obs.group(1)) == identifiers(names, "snake", "observe_")
    space = re.search(r"func get_action_space\(\) -> Dictionary:\n\treturn \{(.*?)\n\t\}",
                      source, re.S)
    assert space and re.findall(r'"(\w+)": \{"size": 1', space.group(1)) == actions
    assert 'return {"obs": current}' in source  # the one key the model has


def test_integration_states_the_behavior_parameters_and_the_control_rate(
    exports: dict[str, Path],
) -> None:
    unity = (exports["mlagents"] / "unity" / "INTEGRATION.md").read_text()
    for row in ("| Vector Observation > Space Size | 6 |",
                "| Vector Observation > Stacked Vectors | 1 |",
                "| Actions > Continuous Actions | 2 |", "| Actions > Discrete Branches | 0 |",
                "| Deterministic Inference | on |", "| Decision Requester > Decision Period | 3 |",
                "| Project Settings > Time > Fixed Timestep | 0.016666667 s"):
        assert row in unity, row
    assert "deterministic_continuous_actions" in unity
    godot = (exports["godot"] / "godot" / "INTEGRATION.md").read_text()
    assert "| Project Settings > Physics > Common > Physics Ticks per Second | 60 |" in godot
    assert "| Sync node > Action Repeat | 3 |" in godot
    assert "Every key that `get_obs()` returns becomes a model input" in godot
    native = (exports["native"] / "INTEGRATION.md").read_text()
    assert "every 0.05 s (20 Hz)" in native and "`goal_dx`" in native


def test_fifty_hertz_needs_another_godot_tick_rate() -> None:
    files = kit_files("godot", synthetic(**{"model.flavor": "godot"}), [("skill_0.onnx", 0)])
    doc, sync = files["godot/INTEGRATION.md"], files["godot/npc_sync.gd"]
    assert "| Project Settings > Physics > Common > Physics Ticks per Second | 100 |" in doc
    assert "| Sync node > Action Repeat | 2 |" in doc and "not the default 60" in doc
    assert "PHYSICS_TICKS_PER_SECOND := 100" in sync and "ACTION_REPEAT := 2" in sync
    unity = kit_files("mlagents", synthetic(), [("skill_0.onnx", 0)])["unity/INTEGRATION.md"]
    assert "| Decision Requester > Decision Period | 1 |" in unity
    assert "| Project Settings > Time > Fixed Timestep | 0.02 s" in unity


@pytest.mark.parametrize(
    ("dt", "default", "integer", "tick", "repeat", "exact"),
    [
        (0.05, 50.0, False, 60.0, 3, True),  # Unity, runner: 1/60 s x 3
        (0.02, 50.0, False, 50.0, 1, True),  # Unity, walker/quadruped: Unity's default
        (0.05, 60.0, True, 60.0, 3, True),  # Godot, runner: the default 60 ticks
        (0.02, 60.0, True, 100.0, 2, True),  # Godot, 50 Hz: not reachable at 60 ticks
        (0.04, 60.0, True, 75.0, 3, True),
        (1 / 30.03, 60.0, True, 60.0, 2, False),  # no whole tick rate gives 30.03 Hz
    ],
)
def test_engine_timing(dt: float, default: float, integer: bool, tick: float, repeat: int,
                       exact: bool) -> None:
    timing = engine_timing(dt, default, integer_ticks=integer, max_repeat=20)
    assert (timing.tick_hz, timing.repeat, timing.exact) == pytest.approx((tick, repeat, exact))
    if exact:
        assert timing.decision_hz == pytest.approx(1 / dt, abs=1e-6)


def test_the_stack_size_comes_from_the_metadata() -> None:
    meta = synthetic(**{HISTORY_KEY: "3", "obs.dim": "18"})
    unity = kit_files("mlagents", meta, [("skill_0.onnx", 0)])
    doc = unity["unity/INTEGRATION.md"]
    assert "| Vector Observation > Space Size | 6 |" in doc
    assert "| Vector Observation > Stacked Vectors | 3 |" in doc and "`[batch, 18]`" in doc
    assert "public const int StackedVectors = 3;" in unity["unity/NpcSkillAgent.cs"]
    godot = kit_files("godot", {**meta, "model.flavor": "godot"}, [("skill_0.onnx", 0)])
    assert "const HISTORY := 3" in godot["godot/npc_skill_controller.gd"]
    with pytest.raises(UserError, match="obs.dim 6 is not the 6 features of a frame times"):
        kit_files("mlagents", synthetic(**{HISTORY_KEY: "3"}), [("skill_0.onnx", 0)])
    # the other layout: obs.names names every stacked column, obs.frame_names one frame
    frames = json.loads(meta["obs.names"])
    stacked = synthetic(**{HISTORY_KEY: "2", "obs.dim": "12", FRAME_NAMES_KEY: json.dumps(frames),
                           "obs.names": json.dumps([f"{n}@{t}" for t in (-1, 0) for n in frames])})
    doc = kit_files("mlagents", stacked, [("skill_0.onnx", 0)])["unity/INTEGRATION.md"]
    assert "| Vector Observation > Space Size | 6 |" in doc and "`[batch, 12]`" in doc


def test_identifiers_are_unique_code_names() -> None:
    names = ['hip "angle"', "a_b", "a-b", "2nd", "", "x/y"]
    assert identifiers(names, "pascal", "Observe") == [
        "ObserveHipAngle", "ObserveAB", "ObserveAB_2", "Observe2nd", "ObserveF4", "ObserveXY"]
    assert identifiers(names, "snake", "") == ["hip_angle", "a_b", "a_b_2", "f2nd", "f4", "x_y"]


# -- the C# template compiled and run against the ML-Agents stubs -----------------------------
def probe(cls: str, metadata: dict[str, str]) -> str:
    """A subclass whose feature i returns i (by the asset's own names), and a Main that
    prints what CollectObservations added and what OnActionReceived applied."""
    names, actions = frame_names(metadata), json.loads(metadata["action.names"])
    observe = identifiers(names, "pascal", "Observe")
    apply = identifiers(actions, "pascal", "Apply")
    features = "\n".join(f"    protected override float {m}() {{ return {i}f; }}"
                         for i, m in enumerate(observe))
    appliers = "\n".join(f"    protected override void {m}(float v) {{ Applied[{i}] = v; }}"
                         for i, m in enumerate(apply))
    return f"""
using System;
using System.Globalization;
using Unity.MLAgents.Actuators;
using Unity.MLAgents.Sensors;

public class Probe : {cls}
{{
    public readonly float[] Applied = new float[{len(actions)}];
{features}
{appliers}
}}

public static class Harness
{{
    static string Line(System.Collections.Generic.IEnumerable<float> values)
    {{
        var parts = new System.Collections.Generic.List<string>();
        foreach (var v in values) parts.Add(v.ToString("R", CultureInfo.InvariantCulture));
        return string.Join(" ", parts.ToArray());
    }}

    public static void Main(string[] args)
    {{
        var probe = new Probe();
        var sensor = new VectorSensor({len(names)});
        probe.CollectObservations(sensor);
        Console.WriteLine(Line(sensor.Recorded));
        foreach (var arg in args)
        {{
            var unit = Array.ConvertAll(arg.Split(','),
                                        s => float.Parse(s, CultureInfo.InvariantCulture));
            probe.OnActionReceived(new ActionBuffers(unit, new int[0]));
            Console.WriteLine(Line(probe.Applied));
        }}
    }}
}}
"""


def compile_and_run(tmp: Path, template: str, harness: str,
                    actions: list[list[float]]) -> tuple[list[float], list[list[float]]]:
    (tmp / "Agent.cs").write_text(template)
    (tmp / "Harness.cs").write_text(harness)
    exe = tmp / "kit.exe"
    built = subprocess.run(["mcs", "-nologo", f"-out:{exe}", str(STUBS), str(tmp / "Agent.cs"),
                            str(tmp / "Harness.cs")], capture_output=True, text=True)
    if built.returncode != 0:
        raise AssertionError(f"mcs failed:\n{built.stdout}{built.stderr}")
    ran = subprocess.run(["mono", str(exe), *(",".join(map(repr, a)) for a in actions)],
                         capture_output=True, text=True, check=True)
    lines = ran.stdout.splitlines()
    parse: Callable[[str], list[float]] = lambda line: [float(v) for v in line.split()]  # noqa: E731
    return parse(lines[0]), [parse(line) for line in lines[1:]]


@needs_mono
def test_the_exported_unity_agent_compiles_and_adds_the_features_in_order(
    exports: dict[str, Path], tmp_path: Path,
) -> None:
    folder = exports["mlagents"]
    meta = asset_metadata(folder / "skill_0.onnx")
    template = (folder / "unity" / "RunnerSkillAgent.cs").read_text()
    observed, applied = compile_and_run(tmp_path, template, probe("RunnerSkillAgent", meta),
                                        [[-1.0, 0.25]])
    assert observed == list(range(len(frame_names(meta))))
    assert applied == [[-1.0, 0.25]]  # the runner's bounds are [-1, 1]


@needs_mono
def test_the_unity_agent_scales_actions_and_survives_awkward_names(tmp_path: Path) -> None:
    meta = synthetic()
    template = kit_files("mlagents", meta, [("skill_0.onnx", 0)])["unity/NpcSkillAgent.cs"]
    observed, applied = compile_and_run(
        tmp_path, template, probe("NpcSkillAgent", meta),
        [[-1.0, 1.0], [0.0, 0.5], [3.0, -7.0]],
    )
    assert observed == [0, 1, 2, 3, 4, 5]
    low, high = np.array([0.0, -2.0]), np.array([10.0, 2.0])
    unit = np.clip(np.array([[-1.0, 1.0], [0.0, 0.5], [3.0, -7.0]]), -1, 1)
    assert np.allclose(applied, low + (unit + 1) / 2 * (high - low), atol=1e-6)


@needs_mono
def test_a_renamed_feature_or_a_syntax_slip_fails_the_compile(tmp_path: Path) -> None:
    meta = synthetic()
    old_probe = probe("NpcSkillAgent", meta)
    renamed = synthetic(**{"obs.names": json.dumps(
        ['hip "angle"', "a_b", "a-b", "2nd", "x/z", "MaxStep"])})
    template = kit_files("mlagents", renamed, [("skill_0.onnx", 0)])["unity/NpcSkillAgent.cs"]
    with pytest.raises(AssertionError, match="ObserveXY"):
        compile_and_run(tmp_path, template, old_probe, [])
    slipped = kit_files("mlagents", meta, [("skill_0.onnx", 0)])["unity/NpcSkillAgent.cs"]
    slipped = slipped.replace("AddObservation(ObserveAB());", "AddObservation(ObserveAB())")
    with pytest.raises(AssertionError, match="mcs failed"):
        compile_and_run(tmp_path, slipped, old_probe, [])


# -- issue 27: what the kits quote is escaped where it lands; names too long refused --------
HOSTILE_RUN = "<img src=x onerror=alert(1)>"
HOSTILE_NAMES = ["</summary>", "<!-- x", "a & b", "[url=https://evil.example]x[/url]",
                 "[a](javascript:alert(1))", "<b>x</b>"]


def hostile(flavor: str) -> dict[str, str]:
    return synthetic(**{"model.flavor": flavor, "train.run_id": HOSTILE_RUN,
                        "obs.names": json.dumps(HOSTILE_NAMES), "obs.dim": str(len(HOSTILE_NAMES))})


@pytest.mark.parametrize("flavor", ["native", "mlagents", "godot"])
def test_integration_md_quotes_nothing_as_markup(flavor: str) -> None:
    """A run folder named <img src=x onerror=alert(1)> landed raw in every INTEGRATION.md;
    outside code spans (where Markdown shows text as it is) no '<' and no link is left."""
    kit = kit_files(flavor, hostile(flavor), [("skill_0.onnx", 0), ("bundle.onnx", None)])
    (doc,) = [text for name, text in kit.items() if name.endswith("INTEGRATION.md")]
    assert HOSTILE_RUN not in doc
    assert "&lt;img src=x onerror=alert(1)&gt;" in doc  # shown as the text it is
    outside_code = re.sub(r"`[^`\n]*`", "", doc)
    assert "<" not in outside_code and "](" not in outside_code


@needs_mono
def test_csharp_doc_comments_escape_names_for_mcs_doc(tmp_path: Path) -> None:
    """Names holding </summary> or <!-- made `mcs -doc` flag the doc comments (CS1570, badly
    formed XML); escaped, the XML documentation holds each name as text."""
    import xml.etree.ElementTree as ET

    template = kit_files("mlagents", hostile("mlagents"), [("skill_0.onnx", 0)])[
        "unity/NpcSkillAgent.cs"]
    (tmp_path / "Agent.cs").write_text(template)
    built = subprocess.run(["mcs", "-nologo", "-target:library", f"-doc:{tmp_path / 'doc.xml'}",
                            f"-out:{tmp_path / 'kit.dll'}", str(STUBS), str(tmp_path / "Agent.cs")],
                           capture_output=True, text=True)
    assert built.returncode == 0, built.stdout + built.stderr
    assert "CS1570" not in built.stdout + built.stderr, built.stdout
    doc = ET.parse(tmp_path / "doc.xml")
    summaries = " ".join("".join(m.itertext()) for m in doc.iter("summary"))
    for name in HOSTILE_NAMES:
        assert json.dumps(name) in summaries, name


def test_gdscript_doc_comments_escape_bbcode() -> None:
    """Godot's editor renders BBCode in ## doc comments: a name's [url=...] is [lb]url=..."""
    from gdtoolkit.parser import parser as gd_parser

    kit = kit_files("godot", hostile("godot"), [("skill_0.onnx", 0)])
    script = kit["godot/npc_skill_controller.gd"]
    docs = [line for line in script.splitlines() if line.startswith("## Feature")]
    assert len(docs) == len(HOSTILE_NAMES)
    assert not any("[url" in line or "[/url]" in line or "[a]" in line for line in docs)
    assert any("[lb]url=https://evil.example[rb]x[lb]/url[rb]" in line for line in docs)
    gd_parser.parse(script)


def test_names_too_long_for_an_identifier_are_refused_with_the_limit() -> None:
    """A 3000-character feature name gave C# that does not compile (CS0645 past 512
    characters); the kits refuse it naming the limit, and the native export (no code) is
    still written."""
    from npcskills.exporters.engine_kit import MAX_IDENTIFIER

    assert MAX_IDENTIFIER == 512
    for flavor, prefix in (("mlagents", "Observe"), ("godot", "observe_")):
        longest = "a" * (MAX_IDENTIFIER - len(prefix))  # its identifier: 512 characters
        for name, ok in ((longest, True), (longest + "a", False), ("x" * 3000, False)):
            meta = synthetic(**{"obs.names": json.dumps([name]), "obs.dim": "1",
                                "model.flavor": flavor})
            if ok:
                kit_files(flavor, meta, [("s.onnx", 0)])
            else:
                with pytest.raises(UserError, match=r"over the 512 a kit writes"):
                    kit_files(flavor, meta, [("s.onnx", 0)])
            kit_files("native", dict(meta, **{"model.flavor": "native"}), [("s.onnx", 0)])


@needs_mono
def test_an_identifier_of_the_limit_compiles(tmp_path: Path) -> None:
    from npcskills.exporters.engine_kit import MAX_IDENTIFIER

    meta = synthetic(**{"obs.names": json.dumps(["a" * (MAX_IDENTIFIER - len("Observe"))]),
                        "obs.dim": "1"})
    template = kit_files("mlagents", meta, [("skill_0.onnx", 0)])["unity/NpcSkillAgent.cs"]
    observed, _ = compile_and_run(tmp_path, template, probe("NpcSkillAgent", meta), [])
    assert observed == [0.0]


# -- other runtimes --------------------------------------------------------------------------
def test_cross_runtime_benchmark_matches_onnxruntime(run_dir: Path, tmp_path: Path) -> None:
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import cross_runtime
    finally:
        sys.path.pop(0)
    result = cross_runtime.measure(run_dir, tmp_path)
    files = {(a["flavor"], a["file"]) for a in result["assets"]}
    assert ("native", "bundle.onnx") in files and ("mlagents", "skill_2.onnx") in files
    assert ("godot", "skill_0.onnx") in files and len(files) == 3 * 3 + 1
    assert result["max_abs_diff"]["tract"] <= 1e-5  # the dataset's rows and their range
    assert result["max_abs_diff"]["openvino_f32"] <= 1e-5
    far_out = result["max_abs_diff_far_out"]  # reported, as the export reports its own
    assert all(0 <= far_out[name] < float("inf") for name in ("tract", "openvino_f32"))
    assert all(a["openvino_f32"]["precision"] == "f32" for a in result["assets"])
