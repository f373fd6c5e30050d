"""Engine kits: the integration code and settings an export's metadata implies, written out.

An engine flavor's assets load in Unity ML-Agents or Godot RL Agents, but the engine still
has to feed the features in the asset's order, scale the action and call the model at the
control rate. This module turns the assets' metadata (nothing else: names, bounds,
``control.dt``, the stack size) into

- ``unity/`` (flavor ``mlagents``): an abstract C# ``Agent`` subclass whose
  ``CollectObservations`` adds every feature by name in ``obs.names`` order and whose
  ``OnActionReceived`` maps ``[-1, 1]`` to the character's bounds, and ``INTEGRATION.md``
  with the Behavior Parameters, the Decision Requester and the Fixed Timestep;
- ``godot/`` (flavor ``godot``): an ``AIController3D`` script with ``get_obs()`` /
  ``get_action_space()`` / ``set_action()``, a ``Sync`` subclass that holds the physics tick
  rate, and ``INTEGRATION.md`` with the tick rate and ``action_repeat``;
- ``INTEGRATION.md`` alone for any other flavor (``native``): the same facts for an engine
  that calls onnxruntime itself.

Engine conventions are cited where they are used (docs/asset-format.md, "Engine kits").
Everything here is deterministic text, so an export stays byte-identical.

Every name and id from the metadata is escaped for where it lands: JSON escapes in string
literals and line comments, XML escapes in C#'s ``///`` doc comments (``mcs -doc`` checks
them: a name holding ``</summary>`` or ``<!--`` was warning CS1570), BBCode escapes in
GDScript's ``##`` doc comments (the editor renders ``[url]`` and the like), and Markdown
escapes (HTML's ``<``, ``&`` as entities) in INTEGRATION.md, where a run folder named
``<img src=x onerror=alert(1)>`` landed raw. A name whose identifier would be longer than
:data:`MAX_IDENTIFIER` characters is refused with that limit.
"""

from __future__ import annotations

import html
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from npcskills.data.checks import CONTROL_DT_MAX, CONTROL_DT_MIN
from npcskills.errors import UserError
from npcskills.flavors import flavor_record
from npcskills.untrusted import loads_json

__all__ = [
    "FRAME_NAMES_KEY",
    "HISTORY_KEY",
    "KitSpec",
    "Timing",
    "engine_timing",
    "identifiers",
    "kit_files",
]

HISTORY_KEY = "obs.history"
"""Metadata key of the observation stack size k (ML-Agents' Stacked Vectors); absent: 1."""
FRAME_NAMES_KEY = "obs.frame_names"
"""Metadata key of one frame's features when k > 1; absent: ``obs.names``."""

# Engine defaults the kits start from (docs/asset-format.md, "Engine kits"):
UNITY_DEFAULT_TICK_HZ = 50.0  # Project Settings > Time > Fixed Timestep 0.02 s
UNITY_MAX_DECISION_PERIOD = 20  # DecisionRequester.DecisionPeriod is [Range(1, 20)]
UNITY_MAX_STACKED_VECTORS = 50  # BrainParameters.NumStackedVectorObservations [Range(1, 50)]
GODOT_DEFAULT_TICK_HZ = 60.0  # physics/common/physics_ticks_per_second
GODOT_MAX_ACTION_REPEAT = 20  # no hard limit in sync.gd; a search bound only
_RATE_TOLERANCE = 1e-6  # Hz: "exactly" for a rate computed from a float control.dt
MAX_IDENTIFIER = 512
"""The longest identifier a kit writes: C#'s limit (Mono's mcs: 512 characters compile, 513
are error CS0645 "Identifier too long"). GDScript has no limit of its own; its kit keeps the
same one, so a name that exports for one engine exports for the other."""


# -- what the kits are made from -------------------------------------------------------------
@dataclass(frozen=True)
class KitSpec:
    """The facts of an export that a kit needs, read from one asset's metadata."""

    flavor: str
    character: str  # env.name; "" for a game's own data
    env_id: str
    run_id: str
    obs_names: tuple[str, ...]  # one decision's features, in the model's input order (D)
    history: int  # k: the model's input is k * D wide, oldest decision first
    action_names: tuple[str, ...]  # (A,)
    action_low: tuple[float, ...]  # (A,)
    action_high: tuple[float, ...]  # (A,)
    control_dt: float  # seconds between two decisions
    skill_files: tuple[tuple[str, int | None], ...]  # (file, skill index; None: the bundle)

    @classmethod
    def from_metadata(
        cls, metadata: Mapping[str, str], skill_files: Sequence[tuple[str, int | None]]
    ) -> KitSpec:
        where = f"{skill_files[0][0] if skill_files else 'asset'} metadata"
        try:
            # one frame's features: obs.frame_names where the asset stacks several frames
            # (obs.names then names every input column), else obs.names
            names = tuple(str(n) for n in loads_json(
                metadata.get(FRAME_NAMES_KEY, metadata["obs.names"]), where))
            dim = int(metadata["obs.dim"])
            history = int(metadata.get(HISTORY_KEY, "1"))
            actions = tuple(str(n) for n in loads_json(metadata["action.names"], where))
            low = tuple(float(v) for v in loads_json(metadata["action.low"], where))
            high = tuple(float(v) for v in loads_json(metadata["action.high"], where))
            dt = float(metadata["control.dt"])
        except (KeyError, ValueError, TypeError) as exc:
            raise UserError(f"{where}: cannot read it for an engine kit ({exc})") from None
        if history < 1 or len(names) * history != dim:
            raise UserError(
                f"{where}: obs.dim {dim} is not the {len(names)} features of a frame times "
                f"{HISTORY_KEY} {history}"
            )
        if not len(actions) == len(low) == len(high) or not all(
            math.isfinite(v) for v in low + high
        ):
            raise UserError(f"{where}: action.names, action.low and action.high disagree")
        if not CONTROL_DT_MIN <= dt <= CONTROL_DT_MAX:  # NaN fails too
            raise UserError(f"{where}: control.dt {dt} is not in [{CONTROL_DT_MIN:g}, "
                            f"{CONTROL_DT_MAX:g}] seconds")
        return cls(
            flavor=metadata.get("model.flavor", ""),
            character=metadata.get("env.name", ""),
            env_id=metadata.get("env.id", ""),
            run_id=metadata.get("train.run_id", ""),
            obs_names=names,
            history=history,
            action_names=actions,
            action_low=low,
            action_high=high,
            control_dt=dt,
            skill_files=tuple(skill_files),
        )

    @property
    def control_hz(self) -> float:
        return 1.0 / self.control_dt

    @property
    def title(self) -> str:
        """``Runner`` for the runner; ``Npc`` for a game's own data."""
        return identifiers([self.character], "pascal", "")[0] if self.character else "Npc"

    @property
    def _origin(self) -> str:
        who = f"character {self.character} ({self.env_id})" if self.character else \
            "a game's own data (no npcskills character)"
        return f"run {self.run_id}, {who}"

    @property
    def origin(self) -> str:
        """Where the assets came from, on one line (JSON-escaped: it goes into line
        comments)."""
        return json.dumps(self._origin, ensure_ascii=True)[1:-1]

    @property
    def origin_md(self) -> str:
        """:attr:`origin` as Markdown text (INTEGRATION.md): nothing in it is markup."""
        return _md_text(self._origin)


# -- control rate ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Timing:
    """A tick rate and ticks per decision: decisions at ``tick_hz / repeat`` Hz."""

    tick_hz: float
    repeat: int
    exact: bool  # tick_hz / repeat is the asset's control rate (within 1e-6 Hz)

    @property
    def decision_hz(self) -> float:
        return self.tick_hz / self.repeat


def engine_timing(
    control_dt: float, default_tick_hz: float, *, integer_ticks: bool, max_repeat: int
) -> Timing:
    """The engine tick rate and ticks per decision that give ``1 / control_dt`` decisions a
    second: the fewest ticks per decision whose tick rate is at least the engine's default,
    so the engine's physics never runs coarser than it ships with. Godot's tick rate is an
    integer (``integer_ticks``); Unity's Fixed Timestep is any float. Where no exact pair
    exists within ``max_repeat``, the rounded tick rate of the fewest ticks per decision,
    marked ``exact=False``."""
    hz = 1.0 / control_dt
    exact = []
    for repeat in range(1, max_repeat + 1):
        tick = hz * repeat
        if integer_ticks:
            if abs(tick - round(tick)) * 1.0 / repeat > _RATE_TOLERANCE or round(tick) < 1:
                continue
            tick = float(round(tick))
        exact.append(Timing(tick, repeat, True))
        if tick >= default_tick_hz - _RATE_TOLERANCE:
            return exact[-1]
    if exact:  # a slow control rate: the finest exact tick rate within max_repeat
        return exact[-1]
    # no whole tick rate gives the rate exactly: the fewest ticks per decision at or above
    # the default, rounded (the kit then states the rate it gives)
    candidates = [
        Timing(float(max(1, round(hz * r))), r, False) for r in range(1, max_repeat + 1)
    ]
    return next((c for c in candidates if c.tick_hz >= default_tick_hz), candidates[-1])


# -- names in code -----------------------------------------------------------------------------
def identifiers(names: Sequence[str], style: str, prefix: str) -> list[str]:
    """One code identifier per name, unique, ASCII: ``pascal`` (``goal_dx`` -> ``GoalDx``,
    C#) or ``snake`` (``goal_dx``, GDScript), each after ``prefix``; a name with no ASCII
    letter or digit becomes its position, and a clash gets its position appended."""
    out: list[str] = []
    seen: set[str] = set()
    for i, name in enumerate(names):
        parts = re.findall(r"[A-Za-z0-9]+", name)
        if style == "pascal":
            body = "".join(p[:1].upper() + p[1:] for p in parts)
        elif style == "snake":
            body = "_".join(p.lower() for p in parts)
        else:
            raise ValueError(style)
        body = body or f"{'F' if style == 'pascal' else 'f'}{i}"
        ident = f"{prefix}{body}"
        if ident[0].isdigit():
            ident = f"{'F' if style == 'pascal' else 'f'}{ident}"
        while ident.lower() in seen:
            ident = f"{ident}_{i}"
        seen.add(ident.lower())
        out.append(ident)
    return out


def _string(text: str) -> str:
    """A C# or GDScript string literal: JSON's escapes are a subset of both languages'."""
    return json.dumps(text, ensure_ascii=True)


def _comment(text: str) -> str:
    """A name inside a line comment: escaped, so no name can end the comment."""
    return json.dumps(text, ensure_ascii=True)


def _xml_comment(text: str) -> str:
    """A name inside a C# ``///`` XML doc comment: JSON-escaped (one line), then XML-escaped
    (``<``, ``>``, ``&``), so ``</summary>`` or ``<!--`` in a name is text, not markup."""
    return html.escape(_comment(text), quote=False)


def _gd_doc(text: str) -> str:
    """A name inside a GDScript ``##`` doc comment, whose BBCode the editor renders: ``[``
    and ``]`` as Godot's ``[lb]`` and ``[rb]``."""
    return _comment(text).replace("[", "\0").replace("]", "[rb]").replace("\0", "[lb]")


_MD_SPECIAL = re.compile(r"([\\`*_\[\]~|])")


def _md_text(text: str) -> str:
    """Text from the metadata in running Markdown: JSON escapes for control characters
    (one line), HTML's ``<``, ``>`` and ``&`` as entities (no tag, no autolink), and the
    punctuation that makes emphasis, code, links or images (``[``: no ``[x](url)`` or
    ``![x](url)`` without it) backslash-escaped."""
    escaped = html.escape(json.dumps(text, ensure_ascii=True)[1:-1], quote=False)
    return _MD_SPECIAL.sub(r"\\\1", escaped)


def _check_identifiers(engine: str, names: Sequence[str], idents: Sequence[str]) -> None:
    """Refuse a name whose identifier is longer than :data:`MAX_IDENTIFIER`."""
    for name, ident in zip(names, idents):
        if len(ident) > MAX_IDENTIFIER:
            raise UserError(
                f"the name {_comment(name[:40])}... ({len(name)} characters) gives a {engine} "
                f"identifier of {len(ident)} characters, over the {MAX_IDENTIFIER} a kit writes "
                "(C#'s limit); rename the feature, or export --flavor native"
            )


def _cs_float(value: float) -> str:
    return f"{value!r}f"


def _rate(hz: float) -> str:
    return f"{hz:.6g}"


def _md_name(text: str) -> str:
    """A name inside a Markdown table cell, as a code span (no markup inside one but the
    backtick that would end it and the ``|`` that would end the cell)."""
    escaped = json.dumps(text, ensure_ascii=True)[1:-1]
    return "`" + escaped.replace("`", "'").replace("|", "\\|") + "`"


def _skill_list(spec: KitSpec, indent: str = "") -> str:
    return "\n".join(
        f"{indent}- `{file}`: " + (f"skill {z}" if z is not None else "the bundle (every skill)")
        for file, z in spec.skill_files
    )


def _feature_table(spec: KitSpec, methods: Sequence[str] | None, column: str = "") -> str:
    if methods is None:
        rows = [f"| {i} | {_md_name(n)} |" for i, n in enumerate(spec.obs_names)]
        return "| # | feature |\n|---|---|\n" + "\n".join(rows)
    rows = [f"| {i} | {_md_name(n)} | `{m}` |" for i, (n, m) in
            enumerate(zip(spec.obs_names, methods))]
    return f"| # | feature | {column} |\n|---|---|---|\n" + "\n".join(rows)


def _action_table(spec: KitSpec, methods: Sequence[str] | None) -> str:
    head = "| # | action | low | high |" + (" code |" if methods else "")
    rule = "|---|---|---|---|" + ("---|" if methods else "")
    rows = []
    for i, name in enumerate(spec.action_names):
        row = f"| {i} | {_md_name(name)} | {spec.action_low[i]!r} | {spec.action_high[i]!r} |"
        rows.append(row + (f" `{methods[i]}` |" if methods else ""))
    return "\n".join([head, rule, *rows])


def _history_note(spec: KitSpec) -> str:
    if spec.history == 1:
        return "One decision's features: no history (obs.history 1)."
    return (
        f"The model reads the last {spec.history} decisions' features, oldest first, "
        f"{len(spec.obs_names)} each ({len(spec.obs_names) * spec.history} inputs); at an "
        "episode start the earlier ones are zeros (ML-Agents' `StackingSensor` order and "
        "reset rule)."
    )


# -- Unity ML-Agents ------------------------------------------------------------------------------
def unity_kit(spec: KitSpec) -> dict[str, str]:
    """``unity/<Title>SkillAgent.cs`` and ``unity/INTEGRATION.md``."""
    if spec.history > UNITY_MAX_STACKED_VECTORS:
        raise UserError(f"obs.history {spec.history}: ML-Agents stacks at most "
                        f"{UNITY_MAX_STACKED_VECTORS} vectors (BrainParameters)")
    cls = f"{spec.title}SkillAgent"
    observe = identifiers(spec.obs_names, "pascal", "Observe")
    apply = identifiers(spec.action_names, "pascal", "Apply")
    _check_identifiers("C#", spec.obs_names, observe)
    _check_identifiers("C#", spec.action_names, apply)
    timing = engine_timing(spec.control_dt, UNITY_DEFAULT_TICK_HZ, integer_ticks=False,
                           max_repeat=UNITY_MAX_DECISION_PERIOD)
    return {f"unity/{cls}.cs": _unity_agent(spec, cls, observe, apply),
            "unity/INTEGRATION.md": _unity_doc(spec, cls, observe, apply, timing)}


def _unity_agent(spec: KitSpec, cls: str, observe: list[str], apply: list[str]) -> str:
    def array(values: Sequence[str]) -> str:
        return "{ " + ", ".join(values) + " }"

    names, actions_ = spec.obs_names, spec.action_names
    collect = "\n".join(
        f"        sensor.AddObservation({m}());  // {i} {_comment(n)}"
        for i, (n, m) in enumerate(zip(spec.obs_names, observe))
    )
    act = "\n".join(
        f"        {m}(Scale(a[{i}], {i}));  // {i} {_comment(n)}"
        for i, (n, m) in enumerate(zip(spec.action_names, apply))
    )
    features = "\n".join(
        f"    /// <summary>Feature {i}, {_xml_comment(n)}: in the character's units, as the traces "
        f"recorded it.</summary>\n    protected abstract float {m}();"
        for i, (n, m) in enumerate(zip(spec.obs_names, observe))
    )
    actions = "\n".join(
        f"    /// <summary>Action {i}, {_xml_comment(n)}: in the character's units, "
        f"{spec.action_low[i]!r} .. {spec.action_high[i]!r}.</summary>\n"
        f"    protected abstract void {m}(float value);"
        for i, (n, m) in enumerate(zip(spec.action_names, apply))
    )
    return f"""\
// Generated by npcskills export (flavor mlagents) from the assets' metadata:
// {spec.origin}.
// Regenerate it with the assets; do not reorder the features.
using System;
using Unity.MLAgents;
using Unity.MLAgents.Actuators;
using Unity.MLAgents.Sensors;

/// <summary>
/// npcskills skills as an ML-Agents Agent. Subclass it and implement every Observe* method
/// (one feature each, in the character's units) and every Apply* method (one action each,
/// in the character's units); a feature renamed in a later export then fails to compile
/// instead of feeding the model the wrong input. Behavior Parameters, Decision Requester
/// and Fixed Timestep: INTEGRATION.md beside this file.
/// </summary>
public abstract class {cls} : Agent
{{
    /// <summary>The features CollectObservations adds, in input order (obs.names).</summary>
    public static readonly string[] ObservationNames = {array([_string(n) for n in names])};
    /// <summary>The actions, in the model's output order (action.names).</summary>
    public static readonly string[] ActionNames = {array([_string(n) for n in actions_])};
    public static readonly float[] ActionLow = {array([_cs_float(v) for v in spec.action_low])};
    public static readonly float[] ActionHigh = {array([_cs_float(v) for v in spec.action_high])};
    /// <summary>Behavior Parameters, Vector Observation, Stacked Vectors (obs.history).</summary>
    public const int StackedVectors = {spec.history};
    /// <summary>Seconds between two decisions (control.dt).</summary>
    public const float ControlDt = {_cs_float(spec.control_dt)};

    public override void CollectObservations(VectorSensor sensor)
    {{
{collect}
    }}

    public override void OnActionReceived(ActionBuffers actions)
    {{
        var a = actions.ContinuousActions;  // [-1, 1], in action.names order
{act}
    }}

    /// <summary>action.low + (a + 1) / 2 * (action.high - action.low) for action i, with a
    /// clamped to [-1, 1].</summary>
    protected static float Scale(float a, int i)
    {{
        float unit = Math.Max(-1f, Math.Min(1f, a));
        return ActionLow[i] + (unit + 1f) * 0.5f * (ActionHigh[i] - ActionLow[i]);
    }}

{features}

{actions}
}}
"""


def _unity_doc(spec: KitSpec, cls: str, observe: list[str], apply: list[str],
               timing: Timing) -> str:
    d, a, k = len(spec.obs_names), len(spec.action_names), spec.history
    fixed = 1.0 / timing.tick_hz
    exact = "" if timing.exact else (
        f"\n\nNo Decision Period up to {UNITY_MAX_DECISION_PERIOD} gives exactly "
        f"{_rate(spec.control_hz)} Hz: these settings give {_rate(timing.decision_hz)} Hz.")
    return f"""\
# Unity ML-Agents kit: {spec.title} skills

Generated by `npcskills export --flavor mlagents` from the assets' metadata ({spec.origin_md}).
For ML-Agents 3.0 and later (model API version 3; docs/asset-format.md, flavor `mlagents`).

## Files

- `{cls}.cs`: an abstract `Agent` subclass. Subclass it, implement each `Observe*` method
  (one feature, in the character's units, as the traces recorded it) and each `Apply*`
  method (one action, in the character's units), and add your subclass to the character's
  GameObject. `CollectObservations` adds the {d} features in the model's input order;
  `OnActionReceived` maps the model's [-1, 1] to each action's bounds.
- The models, one per skill; any of them goes in Behavior Parameters > Model:
{_skill_list(spec, "  ")}

## Behavior Parameters (on the agent's GameObject)

| field | value | why |
|---|---|---|
| Behavior Type | Inference Only | the model decides; no trainer, no heuristic |
| Vector Observation > Space Size | {d} | the features `CollectObservations` adds each decision |
| Vector Observation > Stacked Vectors | {k} | obs.history; the model's `obs_0` is `[batch, {d * k}]` = Space Size x Stacked Vectors |
| Actions > Continuous Actions | {a} | action.names |
| Actions > Discrete Branches | 0 | the assets have no discrete actions |
| Model | one of the `.onnx` files above | one skill per agent; agents may use different skills |
| Deterministic Inference | on | ML-Agents then reads `deterministic_continuous_actions`; off, it reads `continuous_actions`, which in these assets holds the same deterministic action |
| Use Child Sensors | off, unless no child has a sensor component | every other sensor adds an input (`obs_1`, ...) the model does not have |
| Observable Attribute Handling | Ignore | `[Observable]` fields would add observations |

On the Agent component: Max Step 0 (the game ends episodes, not a step count).

## Control rate: {_rate(spec.control_hz)} decisions per second (control.dt {spec.control_dt!r} s)

ML-Agents steps its Academy once per `FixedUpdate`, and the Decision Requester asks for a
decision every Decision Period Academy steps.

| setting | value |
|---|---|
| Project Settings > Time > Fixed Timestep | {fixed:.8g} s ({_rate(timing.tick_hz)} physics steps per second) |
| Decision Requester > Decision Period | {timing.repeat} |
| Decision Requester > Decision Step | 0 |
| Decision Requester > Take Actions Between Decisions | on (the action holds between decisions, as in the character's simulator) |

Fixed Timestep x Decision Period = {fixed:.8g} x {timing.repeat} = {fixed * timing.repeat:.6g} s
per decision.{exact} This is the longest Fixed Timestep, at or below Unity's default
0.02 s, that gives this rate with a whole Decision Period (1 to {UNITY_MAX_DECISION_PERIOD}). The
Fixed Timestep is the whole project's physics step: if the game needs another one, leave
out the Decision Requester and call `RequestDecision()` every {spec.control_dt!r} s of game
time yourself.

## Observations, in the model's input order

{_history_note(spec)}

{_feature_table(spec, observe, "method")}

## Actions, in the model's output order

{_action_table(spec, apply)}
"""  # noqa: E501


# -- Godot RL Agents ------------------------------------------------------------------------------
def godot_kit(spec: KitSpec) -> dict[str, str]:
    """``godot/<title>_skill_controller.gd``, ``godot/npc_sync.gd``, ``godot/INTEGRATION.md``."""
    stem = identifiers([spec.title], "snake", "")[0] + "_skill_controller"
    observe = identifiers(spec.obs_names, "snake", "observe_")
    _check_identifiers("GDScript", spec.obs_names, observe)
    timing = engine_timing(spec.control_dt, GODOT_DEFAULT_TICK_HZ, integer_ticks=True,
                           max_repeat=GODOT_MAX_ACTION_REPEAT)
    return {f"godot/{stem}.gd": _godot_controller(spec, observe),
            "godot/npc_sync.gd": _godot_sync(spec, timing),
            "godot/INTEGRATION.md": _godot_doc(spec, stem, observe, timing)}


def _godot_controller(spec: KitSpec, observe: list[str]) -> str:
    def array(values: Sequence[str]) -> str:
        return "[" + ", ".join(values) + "]"

    reads = "\n".join(
        f"\t\t{m}(),  # {i} {_comment(n)}" for i, (n, m) in enumerate(zip(spec.obs_names, observe))
    )
    space = "\n".join(
        f'\t\t{_string(n)}: {{"size": 1, "action_type": "continuous"}},'
        for n in spec.action_names
    )
    features = "\n\n\n".join(
        f"## Feature {i}, {_gd_doc(n)}: in the character's units, as the traces recorded it.\n"
        f"func {m}() -> float:\n"
        f"\tassert(false, {_string(f'npcskills: implement {m}() (feature {n})')})\n"
        "\treturn 0.0"
        for i, (n, m) in enumerate(zip(spec.obs_names, observe))
    )
    return f"""\
# Generated by npcskills export (flavor godot) from the assets' metadata:
# {spec.origin}.
# Regenerate it with the assets; do not reorder the features.
#
# WARNING: every key of the dictionary get_obs() returns becomes an input of the model,
# by that name (the plugin's ONNXInference.cs). The assets have one input, "obs": return
# nothing else from get_obs(), or inference fails.
extends AIController3D  # AIController2D in a 2D scene: the same methods

## The features get_obs() returns, in the model's input order (obs.names).
const OBS_NAMES := {array([_string(n) for n in spec.obs_names])}
## The actions, in the model's output order (action.names).
const ACTION_NAMES := {array([_string(n) for n in spec.action_names])}
const ACTION_LOW := {array([repr(v) for v in spec.action_low])}
const ACTION_HIGH := {array([repr(v) for v in spec.action_high])}
## Decisions the model reads, oldest first (obs.history); zeros before the episode's first.
const HISTORY := {spec.history}

## The last action, in the character's units, by action name: apply it every physics tick
## (the middle of each action's bounds until the first decision).
var action := {{{", ".join(f"{_string(n)}: {(lo + hi) / 2!r}" for n, lo, hi in
                           zip(spec.action_names, spec.action_low, spec.action_high))}}}
var _stack := []


func get_obs() -> Dictionary:
\tvar current := [
{reads}
\t]
\tif HISTORY == 1:
\t\treturn {{"obs": current}}
\t# get_obs() moves the history on: the Sync node calls it once per decision
\tif _stack.is_empty():
\t\t_stack.resize(HISTORY * OBS_NAMES.size())
\t\t_stack.fill(0.0)
\t_stack = _stack.slice(OBS_NAMES.size()) + current
\treturn {{"obs": _stack.duplicate()}}


func get_reward() -> float:
\treturn 0.0  # inference only


func get_action_space() -> Dictionary:
\treturn {{
{space}
\t}}


func set_action(model_action) -> void:
\t# the plugin clamps continuous actions to [-1, 1] (sync.gd); scale them to the bounds
\tfor i in ACTION_NAMES.size():
\t\tvar unit: float = model_action[ACTION_NAMES[i]][0]
\t\taction[ACTION_NAMES[i]] = ACTION_LOW[i] + (unit + 1.0) / 2.0 * (ACTION_HIGH[i] - ACTION_LOW[i])


func reset():
\tsuper.reset()
\t_stack.clear()


{features}
"""


def _godot_sync(spec: KitSpec, timing: Timing) -> str:
    return f"""\
# Generated by npcskills export (flavor godot) from the assets' metadata:
# {spec.origin}.
# The plugin's Sync node sets Engine.physics_ticks_per_second = speed_up * 60 when it
# starts (sync.gd, _initialize), whatever the project setting. This asset decides
# {_rate(spec.control_hz)} times a second: {int(timing.tick_hz)} physics ticks per second
# with action_repeat {timing.repeat}. Use this script on the Sync node instead of sync.gd.
extends "res://addons/godot_rl_agents/sync.gd"

const PHYSICS_TICKS_PER_SECOND := {int(timing.tick_hz)}
const ACTION_REPEAT := {timing.repeat}


func _initialize():
\tsuper._initialize()
\tEngine.physics_ticks_per_second = int(_get_speedup() * PHYSICS_TICKS_PER_SECOND)
\taction_repeat = ACTION_REPEAT
"""


def _godot_sync_note(spec: KitSpec, timing: Timing) -> str:
    """Whether the plugin's own Sync node will do, or why ``npc_sync.gd`` is needed."""
    ticks = int(timing.tick_hz)
    default = int(GODOT_DEFAULT_TICK_HZ)
    if ticks == default:
        return (f"The plugin's own Sync node keeps {default} ticks per second (it sets "
                f"`speed_up * {default}`), so `npc_sync.gd` is optional here: setting the "
                f"Sync node's Action Repeat to {timing.repeat} is enough.")
    return (f"{_rate(spec.control_hz)} Hz needs {ticks} ticks per second, not the default "
            f"{default}: no whole action_repeat gives {_rate(spec.control_hz)} Hz at "
            f"{default} ticks. The plugin's Sync node sets "
            f"`Engine.physics_ticks_per_second = speed_up * {default}` when it starts "
            f"(`sync.gd`, `_initialize`), over the project setting, so give the Sync node "
            f"the script `npc_sync.gd` (it extends `sync.gd` and sets "
            f"`speed_up * {ticks}` and action_repeat {timing.repeat} after it).")


def _godot_doc(spec: KitSpec, stem: str, observe: list[str], timing: Timing) -> str:
    ticks = int(timing.tick_hz)
    sync = _godot_sync_note(spec, timing)
    exact = "" if timing.exact else (
        f"\n\nNo whole tick rate with an action_repeat up to {GODOT_MAX_ACTION_REPEAT} gives "
        f"exactly {_rate(spec.control_hz)} Hz: these settings give "
        f"{_rate(timing.decision_hz)} Hz.")
    return f"""\
# Godot RL Agents kit: {spec.title} skills

Generated by `npcskills export --flavor godot` from the assets' metadata ({spec.origin_md}).
For the Godot RL Agents plugin (Godot 4, a .NET build: its ONNX inference is C#;
docs/asset-format.md, flavor `godot`).

## Files

- `{stem}.gd`: the AIController script. Implement each `observe_*` function (one feature,
  in the character's units, as the traces recorded it) and apply `action` (by action name,
  in the character's units) to the character every physics tick.
- `npc_sync.gd`: the Sync node's script, holding the tick rate below.
- The models, one per skill (the AIController's Onnx Model Path, or the Sync node's):
{_skill_list(spec, "  ")}

**Every key that `get_obs()` returns becomes a model input**, by that key (the plugin's
`ONNXInference.cs` makes one input per key). These assets have one input, `obs`: return
`{{"obs": [...]}}` and nothing else, or inference fails.

## Control rate: {_rate(spec.control_hz)} decisions per second (control.dt {spec.control_dt!r} s)

The Sync node runs the model every `action_repeat` physics ticks.

| setting | value |
|---|---|
| Project Settings > Physics > Common > Physics Ticks per Second | {ticks} |
| Sync node > Action Repeat | {timing.repeat} |
| Sync node > Control Mode | Onnx Inference |

{ticks} ticks per second / action_repeat {timing.repeat} = {_rate(timing.decision_hz)} decisions
per second.{exact} {sync}

## Observations, in the model's input order

{_history_note(spec)}

{_feature_table(spec, observe, "function")}

## Actions, in the model's output order

`get_action_space()` declares one continuous action of size 1 per name, in this order, so
the plugin sees the {len(spec.action_names)} outputs as action means only; `set_action()`
maps [-1, 1] to the bounds.

{_action_table(spec, None)}
"""


# -- any other flavor -----------------------------------------------------------------------------
def readable_kit(spec: KitSpec) -> dict[str, str]:
    """``INTEGRATION.md``: the facts for an engine that runs the assets itself."""
    contract = flavor_record(spec.flavor)
    units = ("in the character's units (action.low .. action.high)"
             if contract.action_space == "character" else
             "in [-1, 1]: map each with low + (a + 1) / 2 * (high - low)")
    bundle = any(z is None for _, z in spec.skill_files)
    return {"INTEGRATION.md": f"""\
# Integrating the {spec.title} skills (flavor `{spec.flavor}`)

Generated by `npcskills export` from the assets' metadata ({spec.origin_md}).
The tensor contract and every metadata key: docs/asset-format.md.

## Files

{_skill_list(spec)}

## Calling a model

- input `{contract.obs_input}`: float32 `[batch, {len(spec.obs_names) * spec.history}]`,
  the features below in this order, in the character's units{
      "; the bundle also takes `skill`, int64 `[batch]`, each row's skill index" if bundle else ""}
- output `{contract.action_output}`: float32 `[batch, {len(spec.action_names)}]`, {units}
- call it every {spec.control_dt!r} s ({_rate(spec.control_hz)} Hz) and hold the action in
  between (the Unity and Godot kits, `--flavor mlagents` and `--flavor godot`, give those
  engines' tick settings for this rate)

## Observations, in the model's input order

{_history_note(spec)}

{_feature_table(spec, None)}

## Actions, in the model's output order

{_action_table(spec, None)}
"""}


_KITS = {"unity": unity_kit, "godot": godot_kit}


def kit_files(
    flavor: str, metadata: Mapping[str, str], skill_files: Sequence[tuple[str, int | None]]
) -> dict[str, str]:
    """The kit of an export in ``flavor`` (the flavor record's ``engine_kit``), path relative
    to the export folder -> text, from one asset's ``metadata``."""
    spec = KitSpec.from_metadata(metadata, skill_files)
    kit = flavor_record(flavor).engine_kit
    return _KITS[kit](spec) if kit is not None else readable_kit(spec)
