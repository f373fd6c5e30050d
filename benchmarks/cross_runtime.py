"""Every asset of a run's export through onnxruntime, tract and OpenVINO: max |diff|.

The run is exported, into a temporary folder, in every shape an integrator gets: the
native per-skill files and the bundle (``--bundle``), and both engine flavors
(``mlagents``, ``godot``). Each file then runs on the export's own parity inputs (the
offline rows saved in the run, rows over their range and far-out rows, docs/asset-format.md
"Parity") in

- onnxruntime (CPU, one thread): the reference, itself compared with torch by the export
  (``parity_vs_torch``, from the manifest, printed beside it);
- tract (PyPI ``tract``), float32;
- OpenVINO (PyPI ``openvino``) on the CPU, asked for float32
  (``INFERENCE_PRECISION_HINT: f32``), and once more at the CPU plugin's default
  precision, which is bf16 on CPUs with AVX512-BF16 or AMX (the figure a user gets by
  not asking).

The figure is the max |runtime - onnxruntime| per file and set of rows, in the output's
units (the character's for native, [-1, 1] for the engine flavors; the same numbers for
every npcskills character, whose bounds are [-1, 1]); ``max_abs_diff`` is the worst over the
sets the export gates on (the dataset's rows and their range), ``max_abs_diff_far_out``
over the far-out rows, where float32 sums in another order differ most. JSON on stdout.

    pip install -e ".[runtimes]"     # tract and openvino
    python benchmarks/cross_runtime.py --run RUN_DIR [--json OUT]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from npcskills.flavors import flavor_record  # noqa: E402
from npcskills.runtime import MANIFEST, SKILL_INPUT, session_options  # noqa: E402

INSTALL = 'pip install -e ".[runtimes]"  (tract and openvino, from PyPI)'
EXPORTS = (("native", True), ("mlagents", False), ("godot", False))
"""(flavor, bundle) of every export the benchmark makes."""


def missing_runtimes() -> list[str]:
    missing = []
    for module in ("tract", "openvino"):
        try:
            __import__(module)
        except ImportError:
            missing.append(module)
    return missing


def feeds_for(flavor: str, is_bundle: bool, obs: NDArray[np.float32],
              skills: int) -> dict[str, NDArray[Any]]:
    """The inputs a file of ``flavor`` takes, by name (bundle rows cycle through the skills)."""
    contract = flavor_record(flavor)
    feeds: dict[str, NDArray[Any]] = {contract.obs_input: obs}
    if is_bundle:
        feeds[SKILL_INPUT] = (np.arange(len(obs)) % skills).astype(np.int64)
    if contract.state_input is not None:
        feeds[contract.state_input] = np.zeros(len(obs), dtype=np.float32)
    return feeds


class Tract:
    def __init__(self, path: Path) -> None:
        import tract

        model = tract.onnx().load(str(path))
        self.names = [model.input_name(i) for i in range(model.input_count())]
        self.outputs = [model.output_name(i) for i in range(model.output_count())]
        self.runnable = model.into_model().into_runnable()  # consumes ``model``

    def __call__(self, feeds: dict[str, NDArray[Any]], output: str) -> NDArray[np.float32]:
        result = self.runnable.run([feeds[n] for n in self.names])
        return np.asarray(result[self.outputs.index(output)].to_numpy())


class OpenVino:
    def __init__(self, path: Path, precision: str | None) -> None:
        import openvino as ov

        core = ov.Core()
        config = {} if precision is None else {"INFERENCE_PRECISION_HINT": precision}
        self.compiled = core.compile_model(core.read_model(str(path)), "CPU", config)
        self.precision = self.compiled.get_property("INFERENCE_PRECISION_HINT").get_type_name()

    def __call__(self, feeds: dict[str, NDArray[Any]], output: str) -> NDArray[np.float32]:
        result = self.compiled(feeds)
        return np.asarray(result[self.compiled.output(output)])


def compare(path: Path, flavor: str, is_bundle: bool, skills: int,
            observations: dict[str, NDArray[np.float32]]) -> dict[str, Any]:
    """Max |runtime - onnxruntime| per runtime and input kind for one file."""
    output = flavor_record(flavor).action_output
    reference = ort.InferenceSession(str(path), sess_options=session_options(1),
                                     providers=["CPUExecutionProvider"])
    runtimes: dict[str, Any] = {
        "tract": Tract(path),
        "openvino_f32": OpenVino(path, "f32"),
        "openvino_default": OpenVino(path, None),
    }
    figures: dict[str, Any] = {name: {} for name in runtimes}
    for kind, obs in observations.items():
        feeds = feeds_for(flavor, is_bundle, obs, skills)
        expected = reference.run([output], feeds)[0].astype(np.float64)  # (N, A)
        for name, runtime in runtimes.items():
            got = runtime(feeds, output).astype(np.float64)
            diff = np.abs(got - expected)
            diff[~np.isfinite(diff)] = np.inf
            figures[name][kind] = float(diff.max())
    figures["openvino_default"]["precision"] = runtimes["openvino_default"].precision
    figures["openvino_f32"]["precision"] = runtimes["openvino_f32"].precision
    return figures


def measure(run_dir: Path, out: Path) -> dict[str, Any]:
    from npcskills.exporters.onnx import export, parity_observations

    from npcskills.rundir import load_completed

    run = load_completed(run_dir)
    observations = parity_observations(run)
    assets = []
    for flavor, bundle in EXPORTS:
        folder = out / flavor
        export(run_dir, folder, flavor=flavor, bundle=bundle)
        manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        for entry in manifest["files"]:
            is_bundle = entry["skill"] is None
            figures = compare(folder / entry["file"], flavor, is_bundle, run.policies.skills,
                              observations)
            assets.append({"flavor": flavor, "file": entry["file"],
                           "parity_vs_torch": {k: v["max_abs_diff"]
                                               for k, v in entry["parity"].items()},
                           **figures})
    import openvino
    import tract

    def worst(name: str, far_out: bool = False) -> float:
        """Over the sets the export gates on (dataset, in range), or over the far-out rows."""
        kinds = ["far_out"] if far_out else [k for k in observations if k != "far_out"]
        return max(a[name][kind] for a in assets for kind in kinds)

    return {
        "run_dir": str(run_dir),
        "env": run.policies.env,
        "skills": run.policies.skills,
        "observations": {k: len(v) for k, v in observations.items()},
        "reference": f"onnxruntime {ort.__version__}, CPU, 1 thread",
        "versions": {"onnxruntime": ort.__version__, "tract": tract.version(),
                     "openvino": openvino.__version__},
        "max_abs_diff_far_out": {name: worst(name, far_out=True)
                                 for name in ("tract", "openvino_f32", "openvino_default")},
        "max_abs_diff": {
            "tract": worst("tract"),
            "openvino_f32": worst("openvino_f32"),
            "openvino_default": worst("openvino_default"),
            "onnxruntime_vs_torch": {kind: max(a["parity_vs_torch"][kind] for a in assets)
                                     for kind in observations},
        },
        "openvino_default_precision": assets[0]["openvino_default"]["precision"],
        "assets": assets,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a completed run directory")
    parser.add_argument("--json", type=Path, help="also write the JSON here")
    args = parser.parse_args(argv)
    missing = missing_runtimes()
    if missing:
        print(f"error: {', '.join(missing)} not installed; install with {INSTALL}",
              file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        result = measure(args.run, Path(tmp))
    text = json.dumps(result, indent=2)
    if args.json:
        from npcskills.fileio import atomic_write_text

        atomic_write_text(args.json, text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
