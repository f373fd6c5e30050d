"""The body suite (issue 25): skills on Gymnasium bodies nobody tuned, from files alone.

On ``HalfCheetah-v5``, ``Hopper-v5``, ``Walker2d-v5`` and ``Swimmer-v5`` (Hopper and
Walker2d fall; Swimmer has no terminal state), one data protocol for every body
(body_data.py: experts from a library, other players, shares fixed once), then per body and
training seed, for each algorithm:

1. **Train from the files alone** (``character: null``) at the trainer's defaults. The only
   keys set per body are the data paths and which features are the task and which may
   differ: ``features.expert`` the forward velocity (the root's x velocity),
   ``features.diversity`` the posture (every ``qpos`` feature of the observation: torso
   height and pitch where the body has them, joint angles). ``--set key=value`` reaches
   the trainer as ``npcskills train --set`` does (``npcskills.config.loading.parse_overrides``).
2. **Export** with ``npcskills.exporters.onnx.export(..., bundle=True)``; the parity figures
   come from its manifest entries. A refused export (ParityError) is recorded as a failed
   bar, and its skills are then driven through their torch policies (the gate's reference)
   so that the method's figures are still measured.
3. **Drive** every skill through :mod:`npcskills.runtime` alone (gymdrive.py), 5 episodes
   of 1000 steps from reset seeds disjoint from the data's; the expert on the same seeds.
4. **Record** the training's warning lines (``train_warnings``: a skill that clones play
   unlike the expert's or two kinds of play, expert features that cannot tell the expert
   from the rest, weight on failures), so the suite shows whether they fire where skills
   fail and stay silent elsewhere.
5. **Measure** per skill its mean forward speed (``info["x_velocity"]``) against the
   expert's, its falls (an episode that ended on a terminal state before the time limit),
   and per skill set the identifiability (nearest-centroid leave-one-out on the episodes'
   mean posture, in the offline data's standard deviations) and the successor-feature
   spread (mean pairwise distance of psi over the normalised posture, ``gamma`` the run's,
   as ``npcskills eval --baseline`` computes it), DOI's against SMODICE's.

Prints JSON with the bars (every DOI skill at least 0.7x the expert's speed, no falls,
identifiability at least 0.8, SF spread at least 1.5x SMODICE's) and pass/fail per body
and seed; writes it to ``OUT/result.json`` atomically.

    python benchmarks/bodies.py [--bodies hopper ...] [--seeds 0 1 2]
        [--algorithms doi smodice bc] [--set key=value ...] [--out DIR] [--cache DIR]
        [--budget STEPS] [--quick]

``--quick``: tiny everything (a search of a few hundred steps, six offline episodes of 30
steps, a few training steps through ``--set``; seconds), for tests/test_bodies.py.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import body_data as bd
import body_experts as be
import gymdrive
import numpy as np
import yaml
from gymdrive import Episode, skill_identifiability
from npcskills.exporters.onnx import ParityError, export

from npcskills.config.loading import parse_overrides
from npcskills.data.dataset import OfflineDataset
from npcskills.errors import Diverged, UserError
from npcskills.evaluate.metrics import pairwise_distances, successor_features
from npcskills.fileio import atomic_write_text
from npcskills.rundir import load_completed
from npcskills.train.lifecycle import train

BARS = {"doi_speed_vs_expert": 0.7, "falls": 0, "identifiability": 0.8,
        "sf_spread_vs_smodice": 1.5}
EVAL_EPISODES = 5
BUDGET = 100_000
"""Env steps of each full ARS search (body_experts.py); the posture searches take a third."""
QUICK = bd.Sizes(budget=300, episodes=6, steps=30, trace_episodes=2)
QUICK_SET = ("skills=2", "networks.hidden=[16]", "networks.policy_hidden=[16]",
             "optimiser.batch_size=32", "ratios.discriminator_steps=4",
             "ratios.expert_value_steps=4", "loop.skill_init_steps=2",
             "loop.outer_iterations=1", "loop.value_steps=2", "loop.skill_steps=2",
             "extraction.steps=4")
"""``--quick``'s trainer sizes, given as ``--set`` pairs before the user's own."""


def training_config(dataset: Path, traces: Path, algorithm: str, seed: int,
                    task: str, posture: Sequence[str]) -> dict[str, Any]:
    """Everything the suite sets: the files, the task and what may differ."""
    return {"algorithm": algorithm, "seed": seed, "character": None,
            "data": {"dataset": str(dataset), "traces": str(traces)},
            "features": {"expert": [task], "diversity": list(posture)}}


class BodyRun:
    """One body: its players and files (made once), then every training seed."""

    def __init__(self, body: be.Body, args: argparse.Namespace) -> None:
        self.body, self.args = body, args
        self.sizes = QUICK if args.quick else bd.Sizes(budget=args.budget)
        self.out: Path = args.out / body.name
        self.env = gymdrive.make_env(body.env_id, self.sizes.steps)
        self.names = be.observation_names(self.env)
        self.posture = be.posture_names(self.env)
        self.task = be.forward_velocity_name(self.env)
        self.div_cols = [self.names.index(n) for n in self.posture]
        self.walls: dict[str, float] = {}

    def files(self) -> dict[str, Any]:
        """Players, the Minari dataset and the traces; the expert on the evaluation seeds."""
        started = time.perf_counter()
        self.table = bd.players(self.body, self.sizes, self.args.cache, self.env)
        self.walls["experts_s"] = time.perf_counter() - started
        started = time.perf_counter()
        self.dataset_path, self.traces_path = self.out / "offline", self.out / "expert.npz"
        episodes, kinds = bd.collect_offline(self.body, self.table, self.sizes,
                                             self.dataset_path, self.names)
        bd.write_traces(self.traces_path, self.env, self.table["expert"], self.sizes, self.names)
        self.data = OfflineDataset.load(self.dataset_path)  # back through npcskills' reader
        self.walls["data_s"] = time.perf_counter() - started
        played = np.concatenate([e.states[:-1] for e in episodes])
        columns = self.data.observations[:, self.div_cols]
        self.div_mean, self.div_std = columns.mean(axis=0), np.maximum(columns.std(axis=0), 1e-6)
        self.seeds = [bd.EVAL_SEED0 + i for i in range(2 if self.args.quick else EVAL_EPISODES)]
        expert_eval = [be.rollout(self.env, self.table["expert"], s, self.sizes.steps)
                       for s in self.seeds]
        self.expert_speed = float(np.mean([e.speed for e in expert_eval]))
        return {
            "env": self.body.env_id, "observation_names": list(self.names),
            "expert_features": [self.task], "diversity_features": list(self.posture),
            "expert": {**be.speed_and_falls(expert_eval), "eval_seeds": self.seeds,
                       "forward_speed_per_episode": [round(e.speed, 3) for e in expert_eval]},
            "players": bd.player_report(episodes, kinds, self.div_cols, self.posture),
            "files": {"dataset": str(self.dataset_path), "traces": str(self.traces_path),
                      "transitions": self.data.size, "episodes": self.data.num_episodes,
                      "read_back_max_abs_diff": float(np.max(np.abs(
                          self.data.observations.astype(np.float64) - played)))},
        }

    def seed(self, seed: int) -> dict[str, Any]:
        """Every algorithm at one training seed, and the bars."""
        out: dict[str, Any] = {"algorithms": {}}
        for algorithm in self.args.algorithms:
            out["algorithms"][algorithm] = self.algorithm(algorithm, seed)
        out["bars"] = bars(out["algorithms"], self.body.falls)
        out["pass"] = all(b["met"] for b in out["bars"].values())
        return out

    def algorithm(self, algorithm: str, seed: int) -> dict[str, Any]:
        where = self.out / f"seed{seed}" / algorithm
        if where.exists():
            shutil.rmtree(where)  # the suite's own output: a rerun starts clean
        where.mkdir(parents=True)
        config = where / "config.yaml"
        atomic_write_text(config, yaml.safe_dump(training_config(
            self.dataset_path, self.traces_path, algorithm, seed, self.task, self.posture),
            sort_keys=False))
        walls: dict[str, float] = {}
        started = time.perf_counter()
        try:  # a run that diverges is a figure of the suite, not the end of it
            trained = train(config, (*(QUICK_SET if self.args.quick else ()), *self.args.set),
                            out=where / "run", quiet=True)
        except Diverged as exc:
            walls["train_s"] = time.perf_counter() - started
            return {"train_failed": str(exc), "wall_seconds": _rounded(walls)}
        walls["train_s"] = time.perf_counter() - started
        summary = trained.summary
        result: dict[str, Any] = {
            "constraints_met": summary.get("constraints_met"),
            # what the training warned about (issue 25 item 5), beside the skills in motion
            "train_warnings": [*summary.get("unlike_expert", []),
                               *summary.get("mixed_play", []),
                               *([summary["expert_indistinct"]]
                                 if summary.get("expert_indistinct") else []),
                               *summary["terminal_diagnostics"]["warnings"]],
        }
        started = time.perf_counter()
        try:
            exported = export(where / "run", where / "onnx", bundle=True)
            # the export's parity per file and set (dataset rows, in range, far out)
            result["parity"] = {f["file"]: f["parity"] for f in exported.files}
        except ParityError as exc:  # issue 25 item 4: the skills are still measured
            result["export_refused"] = str(exc)
        walls["export_s"] = time.perf_counter() - started
        started = time.perf_counter()
        if "export_refused" in result:
            result["driven_through"] = "torch: the export was refused"
            skills = gymdrive.drive_torch(where / "run", self.env, self.names, self.seeds,
                                          self.sizes.steps)
        else:
            result["driven_through"] = "npcskills.runtime (onnxruntime)"
            skills = gymdrive.drive(where / "onnx", self.env, self.names, self.seeds,
                                    self.sizes.steps)
        walls["drive_s"] = time.perf_counter() - started
        gamma = float(load_completed(where / "run").config.ratios.gamma)
        result.update(self.figures(skills, gamma))
        result["wall_seconds"] = _rounded(walls)
        return result

    def figures(self, skills: list[list[Episode]], gamma: float) -> dict[str, Any]:
        psi = np.stack([successor_features(
            [(e.states[:, self.div_cols] - self.div_mean) / self.div_std for e in skill], gamma)
            for skill in skills])  # (Z, |Dv|)
        rows = []
        for skill in skills:
            speed = float(np.mean([e.speed for e in skill]))
            means = np.mean([e.states[:, self.div_cols].mean(axis=0) for e in skill], axis=0)
            rows.append({"forward_speed": round(speed, 3),
                         "vs_expert": _ratio(speed, self.expert_speed),
                         "falls": int(sum(e.terminated for e in skill)),
                         "forward_speed_per_episode": [round(e.speed, 3) for e in skill],
                         "posture_mean": {n: round(float(v), 3)
                                          for n, v in zip(self.posture, means)}})
        ident = skill_identifiability(skills, self.div_cols, self.div_mean, self.div_std)
        return {"skills": rows, "identifiability": ident,
                "successor_feature_distance": pairwise_distances(psi)}


def bars(algorithms: dict[str, Any], falls_count: bool) -> dict[str, Any]:
    """The issue's bars on DOI's figures (SMODICE's for the spread ratio)."""
    doi, smodice = algorithms.get("doi"), algorithms.get("smodice")
    if doi is None:
        return {}
    skills = doi.get("skills")
    if skills is None:  # training diverged: nothing was driven
        return {"DOI trained": {"measured": doi.get("train_failed"), "met": False}}
    ratios = [s["vs_expert"] for s in skills]
    worst = None if None in ratios else min(ratios)  # None: the expert does not move forward
    out: dict[str, Any] = {
        "every DOI skill >= 0.7x the expert's forward speed": {
            "measured_worst": worst,
            "met": worst is not None and worst >= BARS["doi_speed_vs_expert"]},
        "DOI identifiability >= 0.8": {
            "measured": doi["identifiability"],
            "met": doi["identifiability"] is not None
            and doi["identifiability"] >= BARS["identifiability"]},
    }
    if falls_count:
        total = sum(s["falls"] for s in skills)
        out["no DOI falls"] = {"measured": total, "met": total == BARS["falls"]}
    if "export_refused" in doi:  # the figures above are the torch policies'
        out["DOI exported (bundle)"] = {"measured": doi["export_refused"], "met": False}
    if smodice is not None:
        ours = doi["successor_feature_distance"]["mean_pairwise"]
        theirs = (smodice.get("successor_feature_distance") or {}).get("mean_pairwise")
        ratio = _ratio(ours, theirs) if theirs is not None else None
        out["DOI SF spread >= 1.5x SMODICE's"] = {
            "measured": ratio, "met": ratio is not None and ratio >= BARS["sf_spread_vs_smodice"]}
    return out


def _ratio(ours: float, theirs: float | None) -> float | None:
    return None if theirs is None or theirs <= 0 else round(ours / theirs, 3)


def _rounded(walls: dict[str, float]) -> dict[str, float]:
    return {k: round(v, 2) for k, v in walls.items()}


def run(args: argparse.Namespace) -> dict[str, Any]:
    args.out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {
        "quick": args.quick, "bars": BARS, "seeds": args.seeds, "algorithms": args.algorithms,
        "set": list(args.set), "budget": QUICK.budget if args.quick else args.budget,
        "protocol": {"episodes": (QUICK if args.quick else bd.Sizes(0)).episodes,
                     "steps": (QUICK if args.quick else bd.Sizes(0)).steps,
                     "shares": bd.SHARES, "action_noise": bd.NOISE,
                     "trace_episodes": (QUICK if args.quick else bd.Sizes(0)).trace_episodes},
        "bodies": {},
    }
    # every body's players and files first, then the trainings: a run cut short still has
    # every expert and player figure; the JSON is rewritten after each step
    runs = {}
    for name in args.bodies:
        started = time.perf_counter()
        runs[name] = BodyRun(be.BODIES[name], args)
        result["bodies"][name] = {**runs[name].files(), "seeds": {}}
        runs[name].walls["files_s"] = time.perf_counter() - started
        _write(args.out, result)
    for name, body in runs.items():
        entry = result["bodies"][name]
        for seed in args.seeds:
            started = time.perf_counter()
            entry["seeds"][str(seed)] = body.seed(seed)
            entry["seeds"][str(seed)]["wall_s"] = round(time.perf_counter() - started, 1)
            entry["wall_seconds"] = _rounded(body.walls)
            _write(args.out, result)
        entry["wall_seconds"] = {**_rounded(body.walls), "total_s": round(
            body.walls["files_s"] + sum(s["wall_s"] for s in entry["seeds"].values()), 1)}
    result["pass"] = {name: {seed: s["pass"] for seed, s in entry["seeds"].items()}
                      for name, entry in result["bodies"].items()}
    result["note"] = ("means over the evaluation episodes; wall times on a shared, loaded "
                      "machine move with its load")
    _write(args.out, result)
    return result


def _write(out: Path, result: dict[str, Any]) -> None:
    atomic_write_text(out / "result.json", json.dumps(result, indent=2) + "\n")


def parse(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--bodies", nargs="+", default=list(be.BODIES), choices=list(be.BODIES))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2],
                        help="training seeds")
    parser.add_argument("--algorithms", nargs="+", default=["doi", "smodice", "bc"],
                        choices=["doi", "smodice", "bc"])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a trainer config key, as `npcskills train --set` reads it")
    parser.add_argument("--out", type=Path, default=Path("runs/bodies"))
    parser.add_argument("--cache", type=Path, default=be.DEFAULT_CACHE,
                        help="where the experts are cached (default %(default)s)")
    parser.add_argument("--budget", type=int, default=BUDGET,
                        help="env steps of each full ARS search (default %(default)s)")
    parser.add_argument("--quick", action="store_true", help="tiny everything, for the test")
    args = parser.parse_args(argv)
    try:
        parse_overrides(args.set)  # the trainer's own reading, before minutes of work
    except UserError as exc:
        parser.error(str(exc))
    if args.budget < 8:
        parser.error(f"--budget {args.budget}: env steps of a search, at least 8")
    args.cache = args.cache.expanduser()
    return args


def main(argv: Sequence[str] | None = None) -> None:
    gymdrive.print_json(run(parse(argv)))


if __name__ == "__main__":
    main()
