"""Export flavors: each engine's tensor contract as one record.

A flavor says what an engine's loader looks the tensors up by (input and output names, the
batch axis), what units the action comes out in, the opset written by default, and the
graph's outputs in order (each the action, a pass-through of the recurrent-state
placeholder, or a constant), and the engine kit written beside the assets
(:mod:`npcskills.exporters.engine_kit`). The exporter builds every flavor from its record with one
piece of code, the runtime checks and feeds assets by it, and the CLI's ``--flavor``
choices and help come from :data:`FLAVORS`. Adding a flavor is adding a record here.

This module imports nothing heavy: the CLI reads it to build its options.
"""

from __future__ import annotations

from dataclasses import dataclass

from npcskills.errors import UserError


@dataclass(frozen=True)
class Output:
    """One graph output. ``source``: ``"action"`` (the action, in the flavor's units),
    ``"state"`` (the state placeholder passed through), ``"constant"`` (a float ``[1]``:
    ``value``), or ``"act_dim"`` (a float ``[1]`` holding the action width)."""

    name: str
    source: str
    value: float = 0.0


@dataclass(frozen=True)
class Flavor:
    """A flavor's contract: what an engine's loader looks the tensors up by."""

    name: str
    description: str  # one line, for --help and docs
    obs_input: str
    action_output: str
    action_space: str  # "character": the character's units; "unit": [-1, 1]
    batch_axis: str
    default_opset: int
    outputs: tuple[Output, ...]  # in graph order; one of them is ``action_output``
    state_input: str | None = None  # a recurrent-state placeholder the loader always feeds
    bundle: bool = False  # may carry the bundle's extra ``skill`` input
    stacking: str = "the caller (npcskills.runtime.SkillController keeps each NPC's history)"
    """Who stacks the last ``obs.history`` frames into the input when ``history`` > 1 (for
    the doc string and docs/asset-format.md)."""
    engine_kit: str | None = None  # "unity" or "godot": the kit exporters/engine_kit.py writes

    def __post_init__(self) -> None:
        names = [o.name for o in self.outputs]
        assert self.action_output in names, f"{self.name}: no output named {self.action_output}"
        assert self.action_space in ("character", "unit"), self.action_space
        assert all(o.source in ("action", "state", "constant", "act_dim") for o in self.outputs)
        assert self.state_input is not None or all(o.source != "state" for o in self.outputs)
        assert self.engine_kit in (None, "unity", "godot"), self.engine_kit
        assert self.engine_kit is None or self.action_space == "unit", "engine kits scale [-1, 1]"


MLAGENTS_API_VERSION = 3.0  # ModelApiVersion.MLAgents2_0 in ML-Agents' SentisModelParamLoader

FLAVORS: dict[str, Flavor] = {
    f.name: f
    for f in (
        Flavor(
            name="native",
            description="npcskills' own: obs -> action in the character's units",
            obs_input="obs",
            action_output="action",
            action_space="character",
            batch_axis="batch",
            # 13 loads in Unity Sentis (opsets 7-15), onnxruntime and Godot's onnxruntime
            default_opset=13,
            outputs=(Output("action", "action"),),
            bundle=True,
        ),
        Flavor(
            name="mlagents",
            description="Unity ML-Agents' (Sentis): obs_0 -> actions in [-1, 1]",
            obs_input="obs_0",
            action_output="deterministic_continuous_actions",
            action_space="unit",
            batch_axis="batch",
            # 9 is what ML-Agents' own exporter writes (SerializationSettings.onnx_opset)
            default_opset=9,
            # the order of ML-Agents' ModelSerializer; both action outputs are the
            # deterministic action (the asset is deterministic by design)
            outputs=(
                Output("version_number", "constant", MLAGENTS_API_VERSION),
                Output("memory_size", "constant", 0.0),
                Output("continuous_actions", "action"),
                Output("continuous_action_output_shape", "act_dim"),
                Output("deterministic_continuous_actions", "action"),
            ),
            # StackingSensor orders and zero-fills as npcskills.stacking does
            stacking="ML-Agents: Behavior Parameters' Stacked Vectors = obs.history",
            engine_kit="unity",
        ),
        Flavor(
            name="godot",
            description="Godot RL Agents' (ONNXInference.cs): obs, state_ins -> output in [-1, 1]",
            obs_input="obs",
            action_output="output",
            action_space="unit",
            batch_axis="batch_size",
            default_opset=13,
            outputs=(Output("output", "action"), Output("state_outs", "state")),
            state_input="state_ins",
            stacking="the AIController's get_obs(), which returns the last obs.history frames",
            engine_kit="godot",
        ),
    )
}


def flavor_record(name: str) -> Flavor:
    """The record of flavor ``name`` (UserError naming the known ones)."""
    if name not in FLAVORS:
        raise UserError(f"unknown flavor '{name}'; known: {', '.join(FLAVORS)}")
    return FLAVORS[name]
