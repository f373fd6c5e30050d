"""The export's parity gate: onnxruntime against the torch policy on the inputs an asset sees.

Three sets of policy inputs, each ``(N, I)`` (docs/asset-format.md, "Parity"):

- ``dataset``: the offline rows saved in the run at training time
  (:func:`npcskills.rundir.parity_sample`), so the dataset may be gone;
- ``in_range``: made-up rows inside the data's per-column ``[low, high]`` box widened by
  :data:`IN_RANGE_MARGIN` of its width on each side (a game's states a little beyond the
  recorded ones): the box's centre and its two extreme corners, each column alone at either
  widened end (the others at the mean), 64 random corners and 256 uniform draws;
- ``far_out``: made-up rows far outside anything recorded: zeros, mean +- 10 std, each
  column alone at +-1e3 and +-1e6 (the others at the mean), whole rows of +-1e3 and +-1e6.

The first two are the asset's contract and refuse the export on a miss; ``far_out`` is
evaluated and reported, and refuses only when asked (``strict``, ``--strict-parity``). On
far-out rows float32 summation order, which differs between CPUs and kernels, is all that
moves the actions, over the tolerance on some CPUs while the same assets match torch far
inside it on their dataset rows (issue 25; docs/results/2026-12-20-export-parity.md). An
asset must not be refused on one CPU and passed on another for inputs no game gives it.

The tolerance, in the output's units, is one figure per asset::

    |onnxruntime - torch| <= ATOL * max half range + RTOL * max(|low|, |high|)

- :data:`PARITY_ATOL` (1e-5 half ranges): the network's rounding lives in the tanh's
  [-1, 1] units and is scaled by the half range; a correct export differs from torch by
  summation order only, far below it on in-range rows, while a real bug (a wrong
  normalisation, a dropped tanh, a clipped input) moves actions far above it
  (tests/test_export.py builds each and sees it refused; the figures:
  docs/results/2026-12-20-export-parity.md).
- :data:`PARITY_RTOL` (1e-6 of the largest output, about 8 float32 ulps): the final shift by
  the bounds' midpoint rounds to the output's magnitude, which the half range does not
  bound (bounds [1000, 1002]: a half range of 1, a float32 spacing of 6e-5 at 1000).

For bounds of [-1, 1] (every npcskills character, and the ``unit`` flavors) it is 1.1e-5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import onnxruntime as ort
import torch
from numpy.typing import NDArray

from npcskills.errors import ParityError
from npcskills.flavors import flavor_record
from npcskills.rundir import CompletedRun
from npcskills.runtime import SKILL_INPUT, session_options

__all__ = ["IN_RANGE_MARGIN", "PARITY_ATOL", "PARITY_RTOL", "SETS", "SetParity",
           "check_parity", "parity_observations", "parity_tolerance"]

PARITY_ATOL = 1e-5
"""Max |onnxruntime - torch| per unit of half action range (the absolute term)."""
PARITY_RTOL = 1e-6
"""... plus this fraction of the largest output magnitude (the relative term)."""
IN_RANGE_MARGIN = 0.25
"""The in-range box: the data's per-column [low, high] widened by this much of its width on
each side (a column constant in the data stays at its value)."""
SETS = ("dataset", "in_range", "far_out")
"""The observation sets, in the order they are checked; the first two always gate."""
FAR_OUT = "far_out"


class Model(Protocol):
    """What the gate needs of a built model (exporters.onnx.BuiltModel)."""

    @property
    def file(self) -> str: ...
    @property
    def skill(self) -> int | None: ...
    @property
    def data(self) -> bytes: ...


@dataclass(frozen=True)
class SetParity:
    """One set's figure for one model: the worst |diff| and where, against the tolerance."""

    max_abs_diff: float  # inf when an output is not finite
    worst_row: int
    tolerance: float
    gates: bool  # a miss refuses the export

    @property
    def passed(self) -> bool:
        return self.max_abs_diff <= self.tolerance

    def manifest(self) -> dict[str, Any]:
        """The manifest's entry (JSON has no infinity: a non-finite output is null)."""
        finite = math.isfinite(self.max_abs_diff)
        return {"max_abs_diff": self.max_abs_diff if finite else None,
                "tolerance": self.tolerance, "pass": self.passed, "gates": self.gates}


def parity_observations(run: CompletedRun) -> dict[str, NDArray[np.float32]]:
    """The three sets of policy inputs, by name (:data:`SETS`), each (N, I) float32."""
    saved = run.policies
    return {"dataset": np.array(saved.parity_observations, dtype=np.float32),
            "in_range": _in_range(saved.data_low, saved.data_high, saved.input_mean),
            "far_out": _far_out(saved.input_mean, saved.input_std)}


def _one_at_a_time(mean: NDArray[Any], value: NDArray[Any]) -> NDArray[Any]:
    """(I, I): row j is ``mean`` with column j set to ``value[j]``."""
    rows = np.tile(mean, (len(mean), 1))
    rows[np.arange(len(mean)), np.arange(len(mean))] = value
    return rows


def _in_range(lo: NDArray[np.float32], hi: NDArray[np.float32],
              mean: NDArray[np.float32]) -> NDArray[np.float32]:
    """Rows in the data's box widened by :data:`IN_RANGE_MARGIN` of its width each side."""
    lo64, hi64 = lo.astype(np.float64), hi.astype(np.float64)  # (I,), (I,)
    margin = IN_RANGE_MARGIN * (hi64 - lo64)
    low, high = lo64 - margin, hi64 + margin
    rng = np.random.default_rng(0)
    rows = [((low + high) / 2)[None], low[None], high[None],
            _one_at_a_time(np.clip(mean, low, high), low),
            _one_at_a_time(np.clip(mean, low, high), high),
            np.where(rng.random((64, len(lo))) < 0.5, low, high),  # corners
            low + rng.random((256, len(lo))) * (high - low)]  # uniform draws
    return np.concatenate(rows).astype(np.float32)


def _far_out(mean: NDArray[np.float32], std: NDArray[np.float32]) -> NDArray[np.float32]:
    """Rows far outside anything recorded, reported but not gated by default."""
    dim = len(mean)
    rng = np.random.default_rng(0)
    rows: list[NDArray[Any]] = [np.zeros((1, dim)), (mean - 10 * std)[None],
                                (mean + 10 * std)[None]]
    for value in (1e3, -1e3, 1e6, -1e6):
        rows.append(_one_at_a_time(mean.astype(np.float64), np.full(dim, value)))
    for magnitude in (1e3, 1e6):
        rows.append(np.full((2, dim), magnitude) * np.array([[1.0], [-1.0]]))
        rows.append(magnitude * rng.choice([-1.0, 1.0], size=(16, dim)))
    return np.concatenate(rows).astype(np.float32)


def parity_tolerance(run: CompletedRun, flavor: str) -> float:
    """The largest |onnxruntime - torch| allowed, in the output's units (module docstring)."""
    if flavor_record(flavor).action_space == "unit":
        half, largest = 1.0, 1.0
    else:
        low = run.policies.action_low.astype(np.float64)
        high = run.policies.action_high.astype(np.float64)
        half = float(np.max((high - low) / 2))
        largest = float(np.max(np.maximum(np.abs(low), np.abs(high))))
    return float(f"{PARITY_ATOL * half + PARITY_RTOL * largest:.6g}")  # 1.1e-05, not ...01e-05


def torch_reference(run: CompletedRun, obs: NDArray[np.float32]) -> NDArray[np.float32]:
    """Every skill's deterministic action in [-1, 1] from the torch policy on policy inputs
    ``obs`` (B, I): (Z, B, A)."""
    with torch.no_grad():
        saved = run.policies
        x = (torch.from_numpy(obs) - torch.tensor(saved.input_mean)) / torch.tensor(
            saved.input_std
        )
        unit: NDArray[np.float32] = run.network.deterministic(x).numpy()
    return unit


def _max_diff(run: CompletedRun, model: Model, flavor: str, session: Any,
              obs: NDArray[np.float32]) -> tuple[float, int]:
    """Max |onnxruntime - torch| over ``obs`` (every row under every skill for the bundle)
    and the row of ``obs`` where it is."""
    contract = flavor_record(flavor)
    skills = np.arange(run.policies.skills)
    if model.skill is None:
        feed_obs, rows_skill = np.tile(obs, (run.policies.skills, 1)), np.repeat(skills, len(obs))
    else:
        feed_obs, rows_skill = obs, np.full(len(obs), model.skill)
    unit = torch_reference(run, feed_obs)  # (Z, N, A)
    expected = unit[rows_skill, np.arange(len(feed_obs))]  # (N, A)
    if contract.action_space == "character":
        low, high = run.policies.action_low, run.policies.action_high
        expected = low + (expected + 1.0) / 2.0 * (high - low)
    feeds: dict[str, NDArray[Any]] = {contract.obs_input: feed_obs}
    if model.skill is None:
        feeds[SKILL_INPUT] = rows_skill.astype(np.int64)
    if contract.state_input:
        feeds[contract.state_input] = np.zeros(len(feed_obs), dtype=np.float32)
    got = session.run([contract.action_output], feeds)[0]  # (N, A)
    diff = np.abs(got.astype(np.float64) - expected.astype(np.float64))
    diff[~np.isfinite(diff)] = np.inf
    per_row = diff.max(axis=1)  # (N,)
    row = int(np.argmax(per_row))
    return float(per_row[row]), row % len(obs)


def check_parity(run: CompletedRun, model: Model, flavor: str,
                 observations: dict[str, NDArray[np.float32]],
                 strict: bool = False) -> dict[str, SetParity]:
    """Each set's figure for ``model``; ParityError on a gating set over the tolerance (the
    ``far_out`` set gates only when ``strict``)."""
    tolerance = parity_tolerance(run, flavor)
    session = ort.InferenceSession(model.data, sess_options=session_options(1),
                                   providers=["CPUExecutionProvider"])
    figures = {}
    for name, obs in observations.items():
        worst, row = _max_diff(run, model, flavor, session, obs) if len(obs) else (0.0, 0)
        figure = SetParity(worst, row, tolerance, gates=strict or name != FAR_OUT)
        if figure.gates and not figure.passed:
            asked = " (--strict-parity)" if name == FAR_OUT else ""
            raise ParityError(
                f"parity check failed: {model.file}: max |onnxruntime - torch| = {worst:.3g} > "
                f"{tolerance:.3g} on {name.replace('_', '-')} observations, row {row}{asked}; "
                "nothing was written"
            )
        figures[name] = figure
    return figures
