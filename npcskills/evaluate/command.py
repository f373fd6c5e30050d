"""What ``npcskills eval`` does end to end: measure, draw, write ``RUN_DIR/eval/``, tabulate."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from npcskills.envs import character_class
from npcskills.envs.runner import RunnerEnv
from npcskills.errors import UserError
from npcskills.evaluate import pictures
from npcskills.evaluate.evaluation import (
    BLOCKER_POSITIONS,
    BLOCKER_RADII,
    CompletedRun,
    evaluate,
    load_for_eval,
    skill_policy,
)
from npcskills.fileio import atomic_write_bytes, atomic_write_text, replaced_folder
from npcskills.rollout import Episode, run_episodes
from npcskills.rundir import EVAL_DIR

GIF_FRAMES = 100


def run_eval(
    run_dir: Path, episodes: int, seed: int, baseline: Path | None, blocked: bool
) -> tuple[dict[str, Any], str]:
    """Evaluate ``run_dir`` (and ``baseline`` on the same seeds); returns eval.json and a table."""
    run = load_for_eval(run_dir)
    other = load_for_eval(baseline) if baseline is not None else None
    if other is not None and other.character != run.character:
        raise _mismatch(run, other)
    torch.set_num_threads(1)
    result, rollouts = evaluate(run, episodes, seed, blocked)
    if other is not None:
        result["baseline"], _ = evaluate(other, episodes, seed, blocked)
    # RUN/eval/ is written whole beside itself and swapped in: a failed write keeps the
    # earlier evaluation, never half of each
    with replaced_folder(run_dir / EVAL_DIR, "evaluation") as out:
        result["pictures"] = draw(run, rollouts, out, seed, blocked)
        atomic_write_text(out / "eval.json", json.dumps(result, indent=2) + "\n")
    return result, table(result)


def _mismatch(run: CompletedRun, other: CompletedRun) -> Exception:
    return UserError(
        f"--baseline {other.path} is a {other.character} run, "
        f"{run.path} a {run.character} run"
    )


def draw(
    run: CompletedRun, rollouts: list[list[Episode]], out: Path, seed: int, blocked: bool
) -> list[str]:
    """Every picture of the evaluation; returns the file names written under ``out``."""
    written = _skill_gifs(run, out, seed)
    if run.character == "runner":
        written += _runner_paths(run, rollouts, out, seed, blocked)
    else:
        written += _style_series(run, rollouts, out)
    if pictures.training_curves(
        run.metrics(), run.summary["epsilon"], out / "training_curves.png"
    ):
        written.append("training_curves.png")
    pictures.ratio_split(run.ratios().log_eta, out / "ratio_split.png")
    written.append("ratio_split.png")
    return written


def _skill_gifs(run: CompletedRun, out: Path, seed: int) -> list[str]:
    """One rendered episode per skill: a GIF each, and all of them side by side."""
    cls = character_class(run.simulator)
    written: list[str] = []
    every = max(1, round(1.0 / (cls.control_dt * pictures.GIF_FPS)))
    clips = []
    for z in range(run.skills):
        (episode,) = run_episodes(
            run.simulator,
            skill_policy(run, z),
            1,
            seed,
            render=True,
            frame_every=every,
            max_frames=GIF_FRAMES,
        )
        clips.append(episode.frames)
        atomic_write_bytes(
            out / f"skill_{z}.gif",
            pictures.gif_bytes([pictures.label(f, f"skill {z}") for f in episode.frames]),
        )
        written.append(f"skill_{z}.gif")
    labels = [f"skill {z}" for z in range(run.skills)]
    atomic_write_bytes(out / "skills.gif",
                       pictures.gif_bytes(pictures.side_by_side(clips, labels), keep_size=True))
    written.append("skills.gif")
    return written


def _runner_paths(
    run: CompletedRun, rollouts: list[list[Episode]], out: Path, seed: int, blocked: bool
) -> list[str]:
    """The runner's paths beside the expert's, and with ``blocked`` around a blocker."""
    names = run.policies.observation_names
    traces = run.traces
    if {"x", "y"} <= set(traces.feature_names):
        xy = traces.columns(["x", "y"])
        expert = [xy[traces.episode_ids == i] for i in np.unique(traces.episode_ids)]
    else:
        expert = []
    ix, iy = names.index("x"), names.index("y")
    paths = [[e.observations[:, [ix, iy]] for e in eps] for eps in rollouts]
    pictures.runner_trajectories(expert, paths, out / "trajectories.png")
    written = ["trajectories.png"]
    if blocked:
        kwargs = {
            "blocked": True,
            "blocker_position": BLOCKER_POSITIONS[1],
            "blocker_radius": BLOCKER_RADII[1],
        }
        blocked_paths = [
            [
                e.observations[:, [ix, iy]]
                for e in run_episodes(run.simulator, skill_policy(run, z), 3, seed, kwargs)
            ]
            for z in range(run.skills)
        ]
        obstacles = RunnerEnv(**kwargs).obstacles  # type: ignore[arg-type]
        pictures.runner_trajectories(
            expert,
            blocked_paths,
            out / "trajectories_blocked.png",
            obstacles,
            "runner with a blocker on the straight line",
        )
        written.append("trajectories_blocked.png")
    return written


def _style_series(run: CompletedRun, rollouts: list[list[Episode]], out: Path) -> list[str]:
    """Another character's style features over time, per skill."""
    cls = character_class(run.simulator)
    names = run.policies.observation_names
    features = [f for f in cls.style_features if f in names]
    cols = [names.index(f) for f in features]
    series = [[e.observations[:, cols] for e in eps] for eps in rollouts]
    pictures.style_time_series(series, features, cls.control_dt, out / "style_series.png")
    return ["style_series.png"]


def _row(result: dict[str, Any], z: int, style: list[str]) -> list[str]:
    skill = result["skills"][z]
    div = skill["imitation_divergence"]
    return [
        f"{skill['task_metric']:.2f}±{skill['task_metric_std']:.2f}",
        "n/a" if div is None else f"{div:.2f}",
        *(f"{skill['style'][f]:.3f}" for f in style),
    ]


def table(result: dict[str, Any]) -> str:
    """Skills side by side with the baseline's, then the summary figures."""
    cls = character_class(result["env"])
    style = [f for f in cls.style_features if f in result["skills"][0]["style"]][:3]
    base = result.get("baseline")
    cols = ["task", "imit.div", *style]
    head = ["skill", *[f"{result['algorithm']}:{c}" for c in cols]]
    if base is not None:
        head += [f"{base['algorithm']}:{c}" for c in cols]
    rows = [head]
    for z in range(len(result["skills"])):
        row = [str(z), *_row(result, z, style)]
        if base is not None and z < len(base["skills"]):
            row += _row(base, z, style)
        rows.append(row)
    widths = [max(len(r[i]) for r in rows if i < len(r)) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    expert = result["expert"]
    lines.append(
        f"expert traces: {cls.task_metric_name} {_fmt(expert['task_metric'])}, "
        f"divergence floor {_fmt(expert['imitation_divergence_floor'])}"
    )
    for who in [result] + ([base] if base is not None else []):
        sf = who["successor_feature_distance"]
        line = (
            f"{who['algorithm']}: successor features mean pairwise {sf['mean_pairwise']:.3f}, "
            f"min {sf['min_pairwise']:.3f}"
        )
        ident = who.get("skill_identifiability")
        line += f"; identifiability {_fmt(ident)} (chance {1 / len(who['skills']):.2f})"
        pair = who.get("closest_pair_separation") or {}
        if pair.get("pair"):
            line += (f"; closest pair {pair['pair']} apart by {pair['separation']:.2f} offline "
                     "std")
        falls = [s["falls"] for s in who["skills"]]
        line += f"; falls {falls}"
        if "blocked" in who:
            line += f"; blocked: any-skill success {who['blocked']['any_skill_success']:.2f}"
        lines.append(line)
    return "\n".join(lines)


def _fmt(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"
