"""ONNX asset latency against a bare MLP of the same layer sizes, and 1000 NPCs in one call.

The bare MLP is built here from the same weights: only MatMul/Add/Relu, no normalisation,
tanh or action scaling, so the ratio asset / bare is what baking those into the graph
costs. Both run in onnxruntime with one thread (``npcskills.runtime.session_options``),
through ``session.run`` as an integrator would call them, timed in alternating blocks;
every figure is the median over blocks.

    python benchmarks/onnx_latency.py [--run RUN_DIR] [--blocks 40]

Without ``--run`` a runner run is trained on the fly (a few seconds) with the layer sizes
of ``demos/runner.yaml`` and tiny step counts: latency depends on the layer sizes, not on
how well the skills were trained.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402
from npcskills.exporters.onnx import build_model  # noqa: E402
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from npcskills.flavors import FLAVORS  # noqa: E402
from npcskills.rundir import CompletedRun, load_completed  # noqa: E402
from npcskills.runtime import session_options  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
TINY_STEPS = (
    "data.episodes=12", "data.expert_episodes=3", "discriminator_steps=30",
    "expert_value_steps=30", "skill_init_steps=10", "outer_iterations=2", "value_steps=20",
    "skill_steps=10", "policy_steps=30", "batch_size=256",
)
"""Overrides that make a demo config train in seconds while keeping its layer sizes."""


def tiny_run(character: str, root: Path) -> Path:
    """A run of ``demos/<character>.yaml`` with tiny step counts (demo layer sizes)."""
    from npcskills.train.lifecycle import train

    config = REPO / "demos" / f"{character}.yaml"
    return train(config, TINY_STEPS, out=root / f"{character}-tiny", quiet=True).run_dir


def bare_mlp(run: CompletedRun, skill: int = 0) -> bytes:
    """Skill ``skill``'s layers alone: MatMul/Add/Relu, obs (B, D) -> (B, A)."""
    nodes, inits, x = [], [], "obs"
    for i, layer in enumerate(run.layers):
        inits += [numpy_helper.from_array(layer.weight[skill], f"w{i}"),
                  numpy_helper.from_array(layer.bias[skill], f"b{i}")]
        nodes += [helper.make_node("MatMul", [x, f"w{i}"], [f"m{i}"]),
                  helper.make_node("Add", [f"m{i}", f"b{i}"], [f"a{i}"])]
        x = f"a{i}"
        if i < len(run.layers) - 1:
            nodes.append(helper.make_node("Relu", [x], [f"r{i}"]))
            x = f"r{i}"
    nodes[-1].output[0] = "action"
    graph = helper.make_graph(
        nodes, "bare_mlp",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT,
                                       ["batch", run.policies.obs_dim])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT,
                                       ["batch", run.policies.act_dim])],
        inits,
    )
    opsets = [helper.make_opsetid("", FLAVORS["native"].default_opset)]
    model = helper.make_model(graph, opset_imports=opsets,
                              ir_version=helper.find_min_ir_version_for(opsets))
    return model.SerializeToString()


def session(data: bytes) -> ort.InferenceSession:
    return ort.InferenceSession(data, sess_options=session_options(1),
                                providers=["CPUExecutionProvider"])


def per_call_seconds(calls: dict[str, Callable[[], object]], blocks: int,
                     budget: float = 0.02) -> dict[str, list[float]]:
    """Each call's mean time in each of ``blocks`` blocks of about ``budget`` s. The calls
    take turns block by block, so a change in the machine's load hits them alike; ratios are
    taken block by block (``paired_ratio``)."""
    counts = {}
    for name, call in calls.items():
        for _ in range(20):  # warm up
            call()
        start = time.perf_counter()
        call()
        counts[name] = max(10, int(budget / max(time.perf_counter() - start, 1e-7)))
    samples: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(blocks):
        for name, call in calls.items():
            start = time.perf_counter()
            for _ in range(counts[name]):
                call()
            samples[name].append((time.perf_counter() - start) / counts[name])
    return samples


def paired_ratio(a: list[float], b: list[float]) -> float:
    """Median over blocks of a / b (blocks measured side by side)."""
    return statistics.median(x / y for x, y in zip(a, b))


def measure(run: CompletedRun, blocks: int) -> dict[str, object]:
    asset = session(build_model(run, 0, "native", FLAVORS["native"].default_opset).data)
    bundle = session(build_model(run, None, "native", FLAVORS["native"].default_opset).data)
    bare = session(bare_mlp(run))
    rng = np.random.default_rng(0)
    results: dict[str, object] = {}
    for batch in (1, 1024):
        saved = run.policies
        obs = (saved.obs_mean + saved.obs_std * rng.standard_normal((batch, saved.obs_dim))).astype(
            np.float32
        )
        t = per_call_seconds({
            "asset": lambda o=obs: asset.run(["action"], {"obs": o}),
            "bare": lambda o=obs: bare.run(["action"], {"obs": o}),
        }, blocks)
        ratio = paired_ratio(t["asset"], t["bare"])
        results[f"batch_{batch}"] = {
            "asset_us": round(statistics.median(t["asset"]) * 1e6, 2),
            "bare_mlp_us": round(statistics.median(t["bare"]) * 1e6, 2),
            "ratio": round(ratio, 3),
            "target_ratio": 1.1,
            "met": ratio <= 1.1,
        }
    npcs = 1000
    saved = run.policies
    obs = (saved.obs_mean + saved.obs_std * rng.standard_normal((npcs, saved.obs_dim))).astype(
        np.float32
    )
    skills = (np.arange(npcs) % run.policies.skills).astype(np.int64)
    t = per_call_seconds({
        "asset": lambda: asset.run(["action"], {"obs": obs}),
        "bundle": lambda: bundle.run(["action"], {"obs": obs, "skill": skills}),
        "bare": lambda: bare.run(["action"], {"obs": obs}),
    }, blocks)
    ms = {name: statistics.median(v) * 1e3 for name, v in t.items()}
    results["npcs_1000_one_call"] = {
        "one_skill_asset_ms": round(ms["asset"], 3),
        "bundle_all_skills_ms": round(ms["bundle"], 3),
        "bare_mlp_ms": round(ms["bare"], 3),
        "bundle_over_bare_mlp": round(paired_ratio(t["bundle"], t["bare"]), 3),
        "target_ms": 2.0,
        "met_one_skill_asset": ms["asset"] <= 2.0,
        "met_bundle": ms["bundle"] <= 2.0,
    }
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, help="a run directory (default: train a tiny one)")
    parser.add_argument("--blocks", type=int, default=40)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = args.run if args.run else tiny_run("runner", Path(tmp))
        run = load_completed(run_dir)
        figures = measure(run, args.blocks)
    print(json.dumps({
        "benchmark": "onnx_latency",
        "run": str(args.run) if args.run else "tiny on-the-fly (demos/runner.yaml layer sizes)",
        "env": run.policies.env,
        "layer_sizes": [run.policies.obs_dim, *run.policies.hidden, run.policies.act_dim],
        "skills": run.policies.skills,
        "onnxruntime": ort.__version__,
        "threads": 1,
        "compared_against": "bare MLP (MatMul/Add/Relu of skill 0, same sizes), same session "
                            "options; alternating blocks, medians; ratios block by block",
        **figures,
    }, indent=2))


if __name__ == "__main__":
    main()
