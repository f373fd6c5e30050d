"""The ONNX backend: one self-contained ``.onnx`` per skill, an optional bundle, a manifest.

The graph is written node by node with ``onnx.helper`` from the run's numpy weights rather
than traced by ``torch.onnx``: the result does not move when torch's exporter changes, needs
no onnxscript, has no side weight files, keeps a dynamic batch axis, is byte-identical for
the same run, and uses exactly the operators and opset chosen here (docs/asset-format.md,
"Why the graph is built by hand").

Per skill ``z`` (shapes with B the batch, I = history x P input columns, A actions)::

    obs (B, I) -> Sub obs_mean -> Div obs_std                       normalisation
               -> [MatMul W_z -> Add b_z -> Relu] ... -> MatMul -> Add  mean (B, A)
               -> Tanh -> MatMul diag((high - low) / 2) -> Add (high + low) / 2 -> action
                  (the scaling is left out when the bounds are [-1, 1]: it is the identity)

The bundle splits the rows by its ``skill`` input (Equal, NonZero, Gather), runs each
skill's layers on its own rows and puts the means back in row order (ScatterND, over NaN
for rows with an invalid index) before the tanh, so it costs one MLP, not one per skill.

Nothing is written before onnxruntime's output matches the torch policy on the dataset's
rows and on rows over their range with a margin (:mod:`npcskills.exporters.parity`,
:class:`ParityError`); far-out rows are checked and reported in the manifest, and refuse the
export only with ``strict_parity`` (``--strict-parity``).
Each flavor's tensor names, units, default opset and outputs are its record in
:mod:`npcskills.flavors`; one builder serves them all.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from numpy.typing import NDArray
from onnx import TensorProto, helper, numpy_helper

import npcskills
from npcskills.errors import ParityError, UserError
from npcskills.fileio import atomic_write_bytes, atomic_write_text, replaced_folder
from npcskills.flavors import FLAVORS, Flavor, flavor_record
from npcskills.rundir import CompletedRun, latest_run, load_completed
from npcskills.runtime import (
    BUNDLE_INDEX,
    FORMAT_VERSION,
    HISTORY_KEYS,
    MANIFEST,
    METADATA_KEYS,
    SKILL_INPUT,
)

from .engine_kit import kit_files
from .parity import (
    IN_RANGE_MARGIN,
    PARITY_ATOL,
    PARITY_RTOL,
    SETS,
    SetParity,
    check_parity,
    parity_observations,
    parity_tolerance,
)

__all__ = ["ParityError", "build_model", "check_parity", "export", "parity_observations"]

MIN_OPSET, MAX_OPSET = 9, 21
BUNDLE_MIN_OPSET = 11  # ScatterND


@dataclass(frozen=True)
class BuiltModel:
    file: str
    skill: int | None  # None: the bundle
    data: bytes
    metadata: dict[str, str]


@dataclass
class ExportResult:
    out: Path
    run_dir: Path
    flavor: str
    opset: int
    files: list[dict[str, Any]] = field(default_factory=list)  # the manifest's entries
    kit: list[str] = field(default_factory=list)  # the engine kit's files, relative to out
    parity_line: str = ""  # the parity figures in one line, for the command's output


# -- the graph ------------------------------------------------------------------------------
class _Graph:
    """Nodes and initializers in creation order, each node named after its output."""

    def __init__(self) -> None:
        self.nodes: list[onnx.NodeProto] = []
        self.initializers: list[TensorProto] = []

    def const(self, name: str, array: NDArray[Any]) -> str:
        self.initializers.append(numpy_helper.from_array(np.ascontiguousarray(array), name))
        return name

    def op(self, op_type: str, inputs: list[str], output: str, **attrs: Any) -> str:
        self.nodes.append(helper.make_node(op_type, inputs, [output], name=output, **attrs))
        return output

    def scalar_output(self, name: str, value: float) -> str:
        """A constant float [1] output (ML-Agents reads its version and sizes this way)."""
        tensor = numpy_helper.from_array(np.array([value], dtype=np.float32), f"{name}_value")
        return self.op("Constant", [], name, value=tensor)


def _normalise(g: _Graph, run: CompletedRun, obs: str) -> str:
    """(obs - obs_mean) / obs_std, (B, I): each input column by its feature's statistics
    (the same for every frame of a stacked input). Sub and Div round exactly as torch's do, so the
    layers see bit-identical inputs (folding 1/obs_std into the first layer's weights, one
    node fewer, moved the actions on far-out inputs:
    docs/results/2026-12-14-engine-side-timings.md)."""
    x = g.op("Sub", [obs, g.const("obs_mean", run.policies.input_mean)], "obs_centred")
    return g.op("Div", [x, g.const("obs_std", run.policies.input_std)], "obs_normalised")


def _skill_mean(g: _Graph, run: CompletedRun, skill: int, x: str, prefix: str = "") -> str:
    """Skill ``skill``'s MLP on normalised observations ``x`` (n, D) -> pre-tanh mean (n, A)."""
    last = len(run.layers) - 1
    for i, layer in enumerate(run.layers):
        weight, bias = layer.weight[skill], layer.bias[skill]  # (in, out), (out,)
        x = g.op("MatMul", [x, g.const(f"{prefix}layer{i}_weight", weight)],
                 f"{prefix}layer{i}_matmul")
        x = g.op("Add", [x, g.const(f"{prefix}layer{i}_bias", bias)], f"{prefix}layer{i}_out")
        if i < last:
            x = g.op("Relu", [x], f"{prefix}layer{i}_relu")
    return x


def _bundle_mean(g: _Graph, run: CompletedRun, x: str) -> str:
    """Every row through its own skill's MLP only: rows are split by the ``skill`` input
    (Equal/NonZero/Gather), each skill runs on its rows, and ScatterND puts the results
    back in row order. One MLP's work in all, whatever the number of skills."""
    rows, means = [], []
    for z in range(run.policies.skills):
        p = f"skill{z}_"
        mask = g.op("Equal", [SKILL_INPUT, g.const(f"{p}index", np.array([z]))], f"{p}mask")
        where = g.op("NonZero", [mask], f"{p}where")  # (1, n_z)
        flat = g.op("Reshape", [where, g.const(f"{p}flat", np.array([-1]))], f"{p}rows")
        picked = g.op("Gather", [x, flat], f"{p}obs", axis=0)  # (n_z, D)
        means.append(_skill_mean(g, run, z, picked, p))  # (n_z, A)
        rows.append(g.op("Reshape", [where, g.const(f"{p}column", np.array([-1, 1]))],
                         f"{p}scatter_rows"))  # (n_z, 1)
    order = g.op("Concat", rows, "rows_by_skill", axis=0)  # (n, 1), n = B if all are valid
    by_skill = g.op("Concat", means, "means_by_skill", axis=0)  # (n, A) in that order
    # back to row order, over a NaN (B, A): a row whose skill index is outside 0..Z-1 gets
    # NaN actions rather than a plausible wrong one
    rows_b = g.op("Gather", [g.op("Shape", [x], "obs_shape"), g.const("first", np.array([0]))],
                  "batch_size")  # (1,)
    act_dim = g.const("act_dim", np.array([run.policies.act_dim]))
    shape = g.op("Concat", [rows_b, act_dim], "mean_shape",
                 axis=0)  # (2,): [B, A]
    nan = numpy_helper.from_array(np.array([np.nan], dtype=np.float32), "nan")
    base = g.op("ConstantOfShape", [shape], "mean_nan", value=nan)  # (B, A)
    return g.op("ScatterND", [base, order, by_skill], "mean")


def build_model(run: CompletedRun, skill: int | None, flavor: str, opset: int) -> BuiltModel:
    """The ONNX model of skill ``skill`` (None: the bundle) in ``flavor``'s contract."""
    contract = flavor_record(flavor)
    batch, dim, act = contract.batch_axis, run.policies.input_dim, run.policies.act_dim
    g = _Graph()
    normalised = _normalise(g, run, contract.obs_input)  # (B, D)
    if skill is None:
        mean = _bundle_mean(g, run, normalised)
    else:
        mean = _skill_mean(g, run, skill, normalised)
    inputs = [
        helper.make_tensor_value_info(
            contract.obs_input, TensorProto.FLOAT, [batch, dim],
            "observations in obs.names order (obs.history frames of obs.frame_names, oldest "
            "first), the character's units",
        )
    ]
    if skill is None:
        inputs.append(helper.make_tensor_value_info(
            SKILL_INPUT, TensorProto.INT64, [batch], "skill index of each row, 0..skill.count-1"
        ))
    if contract.state_input is not None:
        inputs.append(helper.make_tensor_value_info(
            contract.state_input, TensorProto.FLOAT, [batch], "unused recurrent state (0)"
        ))
    units = "[-1, 1]" if contract.action_space == "unit" else "action.low..action.high"
    _action(g, run, contract, mean)
    outputs = _outputs(g, contract, batch, act, units)
    name = f"skill_{skill}" if skill is not None else "bundle"
    graph = helper.make_graph(g.nodes, f"npcskills_{name}", inputs, outputs, g.initializers)
    opsets = [helper.make_opsetid("", opset)]
    model = helper.make_model(
        graph,
        producer_name="npcskills",
        producer_version=npcskills.__version__,
        opset_imports=opsets,
        ir_version=helper.find_min_ir_version_for(opsets),
        model_version=int(FORMAT_VERSION),
        doc_string=_doc_string(run, skill, flavor, units),
    )
    metadata = _metadata(run, skill, flavor)
    helper.set_model_props(model, metadata)
    onnx.checker.check_model(model, full_check=True)
    return BuiltModel(f"{name}.onnx", skill, model.SerializeToString(deterministic=True), metadata)


def _action(g: _Graph, run: CompletedRun, contract: Flavor, mean: str) -> str:
    """The deterministic action from the pre-tanh mean, named ``contract.action_output``."""
    if contract.action_space == "unit" or (
        np.all(run.policies.action_low == -1.0) and np.all(run.policies.action_high == 1.0)
    ):
        return g.op("Tanh", [mean], contract.action_output)  # the scaling is the identity
    unit = g.op("Tanh", [mean], "action_unit")
    # low + (unit + 1) / 2 * (high - low) as unit @ diag(half range) + mid: one Gemm in
    # onnxruntime, where a Mul and an Add with a broadcast (A,) run row by row (measured:
    # docs/results/2026-12-14-engine-side-timings.md); the off-diagonal zeros add exact zeros
    half = np.diag((run.policies.action_high - run.policies.action_low) / 2)  # (A, A)
    mid = (run.policies.action_high + run.policies.action_low) / 2  # (A,)
    scaled = g.op("MatMul", [unit, g.const("action_half_range", half)], "action_scaled")
    return g.op("Add", [scaled, g.const("action_mid", mid)], contract.action_output)


def _outputs(
    g: _Graph, contract: Flavor, batch: str, act: int, units: str
) -> list[onnx.ValueInfoProto]:
    """The flavor's outputs in its order; nodes for those that are not the action itself."""
    infos = []
    for out in contract.outputs:
        if out.source == "action":
            if out.name != contract.action_output:
                g.op("Identity", [contract.action_output], out.name)
            infos.append(helper.make_tensor_value_info(
                out.name, TensorProto.FLOAT, [batch, act],
                f"actions in action.names order ({units})",
            ))
        elif out.source == "state":
            assert contract.state_input is not None
            g.op("Identity", [contract.state_input], out.name)
            infos.append(helper.make_tensor_value_info(out.name, TensorProto.FLOAT, [batch]))
        else:  # a constant float [1]: ML-Agents reads its version and sizes this way
            g.scalar_output(out.name, float(act) if out.source == "act_dim" else out.value)
            infos.append(helper.make_tensor_value_info(out.name, TensorProto.FLOAT, [1]))
    return infos


def _doc_string(run: CompletedRun, skill: int | None, flavor: str, units: str) -> str:
    c = flavor_record(flavor)
    count = run.policies.skills
    which = f"skill {skill} of {count}" if skill is not None else f"all {count} skills"
    extra = f" + {SKILL_INPUT} int64 [{c.batch_axis}]" if skill is None else ""
    saved = run.policies
    frames = (
        f" (the last {saved.history} frames of {len(saved.policy_features)} features, oldest "
        f"first, zeros before an episode's start; stacked by {c.stacking})"
        if saved.history > 1 else ""
    )
    return (
        f"npcskills {which} for {run.env_id or 'a game (no npcskills character)'}, run "
        f"{run.run_id}. {c.obs_input} float32 [{c.batch_axis}, {saved.input_dim}]{frames}"
        f"{extra} -> "
        f"{c.action_output} float32 [{c.batch_axis}, {run.policies.act_dim}] in {units}: the "
        "deterministic action, observation normalisation and action scaling inside the graph. "
        f"Flavor {flavor}. Metadata keys: see docs/asset-format.md."
    )


def _f32(value: float) -> float:
    """The shortest decimal that reads back as the same float32."""
    return float(str(np.float32(value)))


def _metadata(run: CompletedRun, skill: int | None, flavor: str) -> dict[str, str]:
    version = re.search(r"-v(\d+)$", run.env_id or "")
    kl: float | list[float] = (
        run.policies.kl_estimates[skill] if skill is not None else list(run.policies.kl_estimates)
    )
    meta = {
        "npcskills.format_version": FORMAT_VERSION,
        "npcskills.version": npcskills.__version__,
        "model.flavor": flavor,
        "env.name": run.policies.env or "",
        "env.id": run.env_id or "",
        "env.version": version.group(1) if version else "",
        "obs.names": json.dumps(run.policies.input_names),
        "obs.dim": str(run.policies.input_dim),
        "obs.mean": json.dumps([_f32(v) for v in run.policies.input_mean]),
        "obs.std": json.dumps([_f32(v) for v in run.policies.input_std]),
        "action.names": json.dumps(list(run.policies.action_names)),
        "action.dim": str(run.policies.act_dim),
        "action.low": json.dumps([_f32(v) for v in run.policies.action_low]),
        "action.high": json.dumps([_f32(v) for v in run.policies.action_high]),
        "action.space": flavor_record(flavor).action_space,
        "control.dt": repr(run.policies.control_dt),
        "skill.index": str(skill) if skill is not None else BUNDLE_INDEX,
        "skill.count": str(run.policies.skills),
        "skill.name": f"skill_{skill}" if skill is not None else "bundle",
        "train.algorithm": run.policies.algorithm,
        "train.epsilon": repr(run.policies.epsilon),
        "train.kl_estimate": json.dumps(kl),
        "train.run_id": run.run_id,
        "train.config_sha256": run.config_sha256,
        "data.sha256": run.policies.data_sha256,
        "obs.history": str(run.policies.history),
        "obs.frame_names": json.dumps(list(run.policies.policy_features)),
    }
    assert tuple(meta) == METADATA_KEYS + HISTORY_KEYS, "the runtime's keys and these differ"
    return meta


# -- the export -----------------------------------------------------------------------------
def export(
    run_dir: Path | None = None,
    out: Path | None = None,
    *,
    opset: int | None = None,
    flavor: str = "native",
    bundle: bool = False,
    strict_parity: bool = False,
    runs_root: Path = Path("runs"),
) -> ExportResult:
    """Export every skill of ``run_dir`` (default: the latest completed run) to ``out``;
    ``strict_parity``: far-out observations refuse the export too."""
    opset = _checked_options(flavor, opset, bundle)
    run_dir = latest_run(runs_root) if run_dir is None else run_dir
    run = load_completed(run_dir)
    out = _out_folder(run_dir, out, flavor)
    models = [build_model(run, z, flavor, opset) for z in range(run.policies.skills)]
    if bundle:
        models.append(build_model(run, None, flavor, opset))
    observations = parity_observations(run)
    parity = [check_parity(run, m, flavor, observations, strict_parity)
              for m in models]  # before any write
    result = ExportResult(out=out, run_dir=run_dir, flavor=flavor, opset=opset)
    for model, figures in zip(models, parity):
        result.files.append({
            "file": model.file,
            "sha256": hashlib.sha256(model.data).hexdigest(),
            "bytes": len(model.data),
            "skill": model.skill,
            "parity": {name: figure.manifest() for name, figure in figures.items()},
            "metadata": model.metadata,
        })
    result.parity_line = _parity_line(models, parity, parity_tolerance(run, flavor))
    # the engine kit (or INTEGRATION.md) from the assets' own metadata, after the parity gate
    kit = kit_files(flavor, models[0].metadata, [(m.file, m.skill) for m in models])
    parity_record = {
        "tolerance": parity_tolerance(run, flavor),
        "atol_per_half_range": PARITY_ATOL,
        "rtol_of_largest_output": PARITY_RTOL,
        "in_range_margin": IN_RANGE_MARGIN,
        "strict": strict_parity,
        "observations": {k: len(v) for k, v in observations.items()},
    }
    manifest = _manifest(run, result, parity_record, kit)
    # the whole export is written beside ``out`` and swapped in at the end: a failed write
    # (a full disk, a file size limit) leaves the earlier export as it was
    with replaced_folder(out, "export") as staging:
        for model in models:
            atomic_write_bytes(staging / model.file, model.data)
        for name, text in sorted(kit.items()):
            atomic_write_text(staging / name, text)
        atomic_write_text(staging / MANIFEST,
                          json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    result.kit = sorted(kit)
    return result


def _manifest(run: CompletedRun, result: ExportResult, parity: dict[str, Any],
              kit: dict[str, str]) -> dict[str, Any]:
    """``manifest.json``'s content: the export's provenance, how parity was checked, every
    file's entry and the engine kit's files."""
    return {
        "npcskills.format_version": FORMAT_VERSION,
        "npcskills.version": npcskills.__version__,
        "format": "onnx",
        "flavor": result.flavor,
        "opset": result.opset,
        "run_id": run.run_id,
        "env": run.policies.env,
        "env_id": run.env_id,
        "skills": run.policies.skills,
        "parity": parity,
        "files": result.files,
        "kit": [{"file": name, "sha256": hashlib.sha256(text.encode()).hexdigest()}
                for name, text in sorted(kit.items())],
    }


def _checked_options(flavor: str, opset: int | None, bundle: bool) -> int:
    """The opset to write (the flavor's default when None); UserError on options that clash."""
    contract = flavor_record(flavor)
    opset = contract.default_opset if opset is None else opset
    if not MIN_OPSET <= opset <= MAX_OPSET:
        raise UserError(f"--opset {opset}: this exporter writes opsets {MIN_OPSET} to {MAX_OPSET}")
    if bundle and not contract.bundle:
        raise UserError(
            f"--bundle adds a '{SKILL_INPUT}' input that the {flavor} contract does not have; "
            "export the bundle with a flavor that allows it: "
            + ", ".join(f.name for f in FLAVORS.values() if f.bundle)
        )
    if bundle and opset < BUNDLE_MIN_OPSET:
        raise UserError(f"--bundle needs --opset {BUNDLE_MIN_OPSET} or higher (ScatterND)")
    return opset


def _out_folder(run_dir: Path, out: Path | None, flavor: str) -> Path:
    """Where the export goes: ``out``, or the run's own folder for the flavor; a folder that is
    not an earlier export (files but no manifest) is refused, since it is replaced whole."""
    if out is None:
        out = run_dir / ("onnx" if flavor == "native" else f"onnx-{flavor}")
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: is a file, expected a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MANIFEST).is_file():
        raise UserError(f"{out}: holds files but no {MANIFEST}; an export replaces its whole "
                        "folder, so give a new or empty folder, or an earlier export's")
    return out


def _parity_line(models: list[BuiltModel], parity: list[dict[str, SetParity]],
                 tolerance: float) -> str:
    """One line: the worst |diff| of each set over every file, against the tolerance, and
    which far-out figures are over it (reported, not refused)."""
    worst = {name: max(figures[name].max_abs_diff for figures in parity) for name in SETS}
    over = [m.file for m, figures in zip(models, parity) if not figures["far_out"].passed]
    far = ("far out " + (f"{worst['far_out']:.2g} over it on {', '.join(over)}: reported, "
                         "not refused (--strict-parity refuses)" if over else
                         f"{worst['far_out']:.2g} (reported)"))
    return (f"parity max |onnxruntime - torch| (tolerance {tolerance:.2g}): dataset "
            f"{worst['dataset']:.2g}, in range {worst['in_range']:.2g}, {far}")
