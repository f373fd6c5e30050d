"""Where do a run's weights go around falls? The tables of the "falls are rewarded" analysis.

For a completed run (and optionally its SMODICE baseline): the share of the weight that the
expert ratios, every member and every skill put on the rows of episodes that end in a
terminal and on the expert's own episodes, beside the share of rows, and the mean (median)
weight and R_E at 0, 1, 3, 5, 10 and 20 rows before a terminal. The per-episode behaviour
labels are read here for analysis only (the trainer never reads them).

    python benchmarks/failure_weights.py RUN_DIR [--baseline SMODICE_RUN_DIR]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from npcskills import rundir
from npcskills.data.dataset import OfflineDataset

OFFSETS = (0, 1, 3, 5, 10, 20)


def _offsets(dataset: OfflineDataset) -> tuple[np.ndarray, np.ndarray]:
    """Per row: rows until its episode's terminal (-1 when the episode does not end in one),
    and whether its episode does."""
    ids, ends = dataset.episode_ids, np.flatnonzero(dataset.terminals)
    until = np.full(len(ids), -1)
    for end in ends:
        rows = np.flatnonzero(ids == ids[end])
        until[rows] = end - rows
    return until, until >= 0


def tables(run_dir: Path) -> dict[str, Any]:
    run = rundir.load_completed(run_dir)
    ratios = run.ratios()
    dataset = OfflineDataset.load(run.summary["data"]["dataset"])
    labels = np.asarray(dataset.metadata.extra.get("episode_behaviours") or [])
    until, falling = _offsets(dataset)
    episode_of_row = np.unique(dataset.episode_ids, return_inverse=True)[1]
    expert_rows = (labels[episode_of_row] == "expert") if len(labels) else np.zeros_like(falling)
    weights = {f"expert_member_{i}": np.exp(m) for i, m in enumerate(ratios.log_eta_expert)}
    weights |= {f"skill_{z}": np.exp(s) for z, s in enumerate(ratios.log_eta)}

    def share(w: np.ndarray, rows: np.ndarray) -> float:
        return round(float(w[rows].sum() / w.sum()), 4)

    out: dict[str, Any] = {
        "run": str(run_dir),
        "algorithm": run.summary["algorithm"],
        "expert_features": list(run.config.features.expert or []),
        "terminal_rows": int(dataset.terminals.sum()),
        "rows": int(len(falling)),
        "absorbing_count": ratios.absorbing_count,
        "uniform": {"falling_episodes": share(np.ones(len(falling)), falling),
                    "expert_episodes": share(np.ones(len(falling)), expert_rows)},
        "weights": {},
    }
    for name, w in weights.items():
        w = w / w.mean()
        out["weights"][name] = {
            "falling_episodes_share": share(w, falling),
            "expert_episodes_share": share(w, expert_rows),
            "falling_mean_row_weight": round(float(w[falling].mean()), 3)
            if falling.any() else None,
            "expert_mean_row_weight": round(float(w[expert_rows].mean()), 3)
            if expert_rows.any() else None,
        }
    reward = ratios.reward_expert[0]
    member = np.exp(ratios.log_eta_expert[0])
    member = member / member.mean()
    out["before_terminal"] = {
        str(k): {
            "mean_weight": round(float(member[until == k].mean()), 3),
            "median_weight": round(float(np.median(member[until == k])), 3),
            "mean_R_E": round(float(reward[until == k].mean()), 3),
        }
        for k in OFFSETS
        if (until == k).any()
    }
    out["expert_rows_mean_R_E"] = round(float(reward[expert_rows].mean()), 3) if expert_rows.any() \
        else None
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--baseline", type=Path)
    args = parser.parse_args(argv)
    result = {"benchmark": "failure_weights", "run": tables(args.run_dir)}
    if args.baseline is not None:
        result["baseline"] = tables(args.baseline)
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
