"""Behaviour cloning with a focus: the policy step on the weighed rows only, against the same
step on every drawn row (the trainer before 2026-12-21).

With ``extraction.focus`` a skill's unkept episodes weigh 0, and ``PolicyPhase.step`` cuts
each skill's minibatch to the drawn rows that weigh anything (``extraction.weighed_rows``).
Both variants here are that step of ``SkillTrainer`` on a demo's own data and networks, one
torch thread, each skill keeping the episodes given by ``--kept`` (by default the counts the
walker demo's mode kept at training seed 0: 14, 9, 5, 10, 15 of 150), chosen by a seeded
permutation; "every row" replaces the cut by the identity, which is the arithmetic of the
step before it. The blocks alternate, and each figure is the median of ``--repeats``.

    python benchmarks/bc_weighed_rows.py [--config demos/walker.yaml] [--cache-dir DIR] [--steps 50]
        [--repeats 7] [--kept 14 9 5 10 15]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torch  # noqa: E402

from npcskills.config.loading import load_config  # noqa: E402
from npcskills.train import extraction  # noqa: E402
from npcskills.train.data import prepare  # noqa: E402
from npcskills.train.trainer import SkillTrainer  # noqa: E402

DEMOS = Path(__file__).resolve().parent.parent / "demos"
WALKER_SEED0_KEPT = (14, 9, 5, 10, 15)


def measure(config_path: Path, cache_dir: str | None, steps: int, repeats: int,
            kept: tuple[int, ...]) -> dict[str, object]:
    sets = [f"skills={len(kept)}"] + ([f"data.cache_dir={cache_dir}"] if cache_dir else [])
    config = load_config(config_path, sets)
    torch.set_num_threads(1)
    trainer = SkillTrainer(config, prepare(config, []))
    state, data = trainer.state, trainer.data
    episodes = int(data.episode.max()) + 1
    order = torch.randperm(episodes, generator=torch.Generator().manual_seed(0))
    mask = torch.zeros(len(kept), episodes, dtype=torch.bool)
    for z, k in enumerate(kept):
        mask[z, order.roll(-7 * z)[:k]] = True  # skills' episodes overlap, as modes can
    state.episode_mask = mask
    policy = trainer.phases["policy"]
    cut = extraction.weighed_rows
    widths: list[int] = []

    def counting(idx: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = cut(idx, w)
        widths.append(out[0].shape[1])
        return out

    def block(variant: object) -> float:
        extraction.weighed_rows = variant  # type: ignore[assignment]
        start = time.perf_counter()
        for _ in range(steps):
            policy.step(state)
        return steps / (time.perf_counter() - start)

    every_row = lambda idx, w: (idx, w)  # noqa: E731
    block(counting), block(every_row)  # warm up
    widths.clear()
    rates: dict[str, list[float]] = {"weighed_rows": [], "every_row": []}
    for _ in range(repeats):
        rates["weighed_rows"].append(block(counting))
        rates["every_row"].append(block(every_row))
    extraction.weighed_rows = cut
    fast, slow = (statistics.median(rates[k]) for k in ("weighed_rows", "every_row"))
    return {
        "config": config_path.name,
        "skills": len(kept),
        "kept_episodes": list(kept),
        "of_episodes": episodes,
        "batch": config.optimiser.batch_size,
        "policy_hidden": config.policy_layers(),
        "policy_inputs": data.policy.width,
        "rows_per_step_median": statistics.median(widths),
        "weighed_rows_steps_per_s": round(fast, 1),
        "every_row_steps_per_s": round(slow, 1),
        "speedup": round(fast / slow, 2),
        "repeats": repeats,
        "steps_per_block": steps,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, default=DEMOS / "walker.yaml")
    parser.add_argument("--cache-dir", default=None)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--kept", type=int, nargs="+", default=list(WALKER_SEED0_KEPT))
    args = parser.parse_args()
    print(json.dumps(measure(args.config, args.cache_dir, args.steps, args.repeats,
                             tuple(args.kept)), indent=2))


if __name__ == "__main__":
    main()
