"""What the runtime's NaN/inf check on the observations costs per call.

``SkillPolicy.__call__`` checks ``np.isfinite(obs).all()`` before running the model (the
``nonfinite=`` option, docs/asset-format.md). This times one-observation and 1024-row calls
of a skill with the check (``policy(obs)``) against the same call without it (the policy's
own ``_run``, which the call wraps, so the difference also holds the shape check), and the
finite check alone, in alternating blocks; figures are medians over blocks, in microseconds
per call.

    python benchmarks/runtime_nonfinite_check.py [--run RUN_DIR] [--blocks 30]

Without ``--run`` a runner run is trained on the fly with the layer sizes of
``demos/runner.yaml`` and tiny step counts (benchmarks/onnx_latency.py's ``tiny_run``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from onnx_latency import tiny_run  # noqa: E402

from npcskills.runtime import SkillSet  # noqa: E402


def per_call(fn: Callable[[], object], calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1e6


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", type=Path, help="A completed run directory (default: train one)")
    parser.add_argument("--blocks", type=int, default=30)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        from npcskills.exporters.onnx import export

        run = args.run or tiny_run("runner", Path(tmp))
        out = export(run, Path(tmp) / "onnx").out
        policy = SkillSet.load(out)[0]
        figures = {}
        for rows, calls in ((1, 2000), (1024, 200)):
            obs = np.zeros((rows, len(policy.observation_names)), np.float32)
            x = np.asarray(obs, dtype=np.float32)
            checked, unchecked, alone = [], [], []
            for _ in range(args.blocks):
                checked.append(per_call(lambda o=obs: policy(o), calls))
                unchecked.append(per_call(lambda o=x, r=rows: policy._run(o, None, r), calls))
                alone.append(per_call(lambda o=x: np.isfinite(o).all(), calls))
            figures[f"batch_{rows}"] = {
                "call_us": statistics.median(checked),  # the public call, with every check
                "model_only_us": statistics.median(unchecked),  # _run: no checks
                "finite_check_alone_us": statistics.median(alone),
            }
    report = {"benchmark": "runtime_nonfinite_check", "blocks": args.blocks, **figures}
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
