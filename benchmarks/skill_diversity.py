"""The trainer's targets on every demo config: DOI against the same config as SMODICE.

For each demo, trains it as written (``doi``) and with ``--set algorithm=smodice``, then
prints JSON with, per character: the KL estimates against 1.1 * epsilon, both runs'
``ratio_l1_pairwise`` and their ratio (target: DOI >= 3x SMODICE and >= 0.3) beside each
skill's effective sample size (a high L1 from a few heavy samples is not diversity), the
per-skill style means of the diversity features, and the expert features' ratio-weighted
means beside the expert traces' own means. Exits 1 when a target is missed (and names it
on stderr). Takes about ten minutes on 2 cores.

    python benchmarks/skill_diversity.py [--demos runner walker quadruped] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from npcskills.train.lifecycle import train  # noqa: E402

DEMOS = Path(__file__).resolve().parent.parent / "demos"


def compare(name: str, out: Path) -> dict[str, object]:
    config = DEMOS / f"{name}.yaml"
    doi = train(config, out=out / f"{name}-doi", quiet=True).summary
    smodice = train(config, ("algorithm=smodice",), out=out / f"{name}-smodice", quiet=True).summary
    epsilon = doi["epsilon"]
    l1_doi, l1_smodice = doi["ratio_l1_pairwise"], smodice["ratio_l1_pairwise"]
    return {
        "character": name,
        "epsilon": epsilon,
        "doi_kl_estimates": [round(v, 3) for v in doi["kl_estimates"]],
        "kl_within_1.1_epsilon": all(v <= 1.1 * epsilon for v in doi["kl_estimates"]),
        "doi_imitation_weights": [round(v, 3) for v in doi["imitation_weights"]],
        "doi_ratio_l1_pairwise": round(l1_doi, 3),
        "smodice_ratio_l1_pairwise": round(l1_smodice, 3),
        "doi_effective_sample_size": [round(v, 1) for v in doi["effective_sample_size"]],
        "smodice_effective_sample_size": [
            round(v, 1) for v in smodice["effective_sample_size"]
        ],
        "transitions": doi["data"]["transitions"],
        "l1_doi_over_smodice": round(l1_doi / max(l1_smodice, 1e-12), 2),
        "l1_targets_met": l1_doi >= 3 * l1_smodice and l1_doi >= 0.3,
        "doi_style": [{k: round(v, 3) for k, v in s.items()} for s in doi["style"]],
        "smodice_style": [{k: round(v, 3) for k, v in s.items()} for s in smodice["style"]],
        "doi_expert_feature_means": [
            {k: round(v, 3) for k, v in s.items()} for s in doi["expert_feature_means"]
        ],
        "expert_traces_means": {k: round(v, 3) for k, v in doi["expert_traces_means"].items()},
        "offline_kl_to_expert": round(doi["offline_kl_to_expert"], 3),
        "wall_seconds": {
            "doi": round(doi["wall_seconds"], 1),
            "smodice": round(smodice["wall_seconds"], 1),
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demos", nargs="+", default=["runner", "walker", "quadruped"])
    parser.add_argument("--out", type=Path, default=None, help="keep the run directories here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        results = [compare(name, out) for name in args.demos]
    missed = [
        f"{r['character']}: {target}"
        for r in results
        for target in ("kl_within_1.1_epsilon", "l1_targets_met")
        if not r[target]
    ]
    report = {"benchmark": "skill_diversity", "results": results, "missed": missed}
    print(json.dumps(report, indent=2))
    if missed:
        print("targets missed: " + "; ".join(missed), file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
