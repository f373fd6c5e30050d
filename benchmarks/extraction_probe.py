"""Policy extraction alone, again, on a finished run's ratios: which behaviour cloning turns
the same weighted data into skills that walk (issue 25, item 3).

Loads RUN_DIR's config and its saved ``ratios.npz``, applies ``--set`` overrides (the
``extraction.*`` keys are what this compares: ``weights``, ``focus``, ``steps``), runs only
the trainer's policy phase on the run's own data, and drives every skill's torch policy
(scaled to the action bounds, as the exported asset is) through
:class:`npcskills.runtime.SkillController` in the Gymnasium env, 5 episodes of 1000 steps
from reset seeds 90000-90004 (bodies.py's evaluation seeds). The ratios are fixed, so only
the extraction differs between two probes of one run. Reaches into the trainer's state to
start at the policy phase: a measuring tool, not an API.

    python benchmarks/extraction_probe.py RUN_DIR HalfCheetah-v5 --set extraction.focus=heaviest \\
        --out probe.json

Prints one JSON line (per skill mean forward speed and falls, BC seconds) and writes the
per-episode figures to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import body_experts as be
import gymdrive
import numpy as np
import torch
from numpy.typing import NDArray

from npcskills.config.loading import config_from_dict, from_flat, parse_overrides, to_dict
from npcskills.fileio import atomic_write_text
from npcskills.rundir import Ratios, load_completed
from npcskills.runtime import SkillController
from npcskills.train.data import prepare
from npcskills.train.summary import saved_policies
from npcskills.train.trainer import SkillTrainer

SEEDS = [90_000 + i for i in range(5)]
STEPS = 1000


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _with_absorbing(rows: NDArray[Any], absorbing: NDArray[Any], count: int) -> torch.Tensor:
    """[M, R] log-ratios as the trainer holds them: the absorbing row last when there is one."""
    out = torch.from_numpy(np.asarray(rows, dtype=np.float32))
    if count:
        out = torch.cat([out, torch.from_numpy(np.asarray(absorbing, np.float32))[:, None]], 1)
    return out


def extract(run_dir: Path, overrides: list[str]) -> tuple[Any, Any, float, dict[str, int]]:
    """The run's policies cloned again from its saved ratios under ``overrides``."""
    run = load_completed(run_dir)
    config = config_from_dict(_merge(to_dict(run.config), from_flat(parse_overrides(overrides))[0]))
    data = prepare(config, [])
    trainer = SkillTrainer(config, data)
    ratios: Ratios = run.ratios()
    state = trainer.state
    state.log_eta = _with_absorbing(ratios.log_eta, ratios.log_eta_absorbing,
                                    ratios.absorbing_count)
    state.log_eta_expert = _with_absorbing(ratios.log_eta_expert,
                                           ratios.log_eta_expert_absorbing,
                                           ratios.absorbing_count)
    state.phase, state.step = "policy", 0
    started = time.perf_counter()
    trainer.run()
    seconds = time.perf_counter() - started
    out = trainer.outcome()
    return config, saved_policies(config, data, out), seconds, dict(out.stopped)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("env_id")
    parser.add_argument("--set", action="append", default=[], dest="overrides")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config, saved, seconds, stopped = extract(args.run_dir, args.overrides)
    net = saved.network()
    env = gymdrive.make_env(args.env_id, STEPS)
    names = be.observation_names(env)
    order = [list(saved.action_names).index(n) for n in gymdrive.action_names(env)]
    mean, std = torch.from_numpy(saved.input_mean), torch.from_numpy(saved.input_std)
    skills: list[dict[str, Any]] = []
    for z in range(config.skills):
        def act(x: NDArray[np.float32], z: int = z) -> NDArray[np.float32]:
            with torch.no_grad():
                unit = net.deterministic((torch.from_numpy(x.astype(np.float32)) - mean) / std)
            scaled: NDArray[np.float32] = (saved.action_low + (unit[z].numpy() + 1) / 2
                                           * (saved.action_high - saved.action_low))
            return scaled

        controller = SkillController(act, saved.policy_features or saved.observation_names,
                                     saved.history, 1, names, "probe")
        episodes = gymdrive.drive_controller(controller, order, env, SEEDS, STEPS)
        skills.append({"speed": float(np.mean([e.speed for e in episodes])),
                       "falls": int(sum(e.terminated for e in episodes)),
                       "per_episode": [round(e.speed, 3) for e in episodes]})
    result = {"run": str(args.run_dir), "set": args.overrides, "bc_seconds": round(seconds, 1),
              "stopped": stopped, "skills": skills}
    atomic_write_text(args.out, json.dumps(result, indent=1) + "\n")
    print(json.dumps({"set": args.overrides, "speeds": [round(s["speed"], 3) for s in skills],
                      "falls": [s["falls"] for s in skills], "bc_seconds": round(seconds)}))


if __name__ == "__main__":
    main()
