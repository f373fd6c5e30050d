"""``npcskills demo``: every exported skill in its character's simulator, headless, through
:mod:`npcskills.runtime` alone (onnxruntime; torch is never imported).

The rollouts are :func:`npcskills.rollout.run_episodes` with a :class:`SkillPolicy`'s
controller (its features, its history zero-filled at each episode's start), so the demo sees
exactly what an engine would get from the asset. MuJoCo
pictures need ``MUJOCO_GL=egl`` before mujoco is imported (the CLI sets it).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from npcskills.envs import character_class
from npcskills.errors import UserError
from npcskills.evaluate.pictures import GIF_FPS, MAX_GIF_SECONDS, gif_bytes, side_by_side
from npcskills.fileio import atomic_write_bytes, ensure_writable
from npcskills.rollout import feature_means, run_episodes
from npcskills.runtime import SkillSet


@dataclass
class SkillRow:
    skill: int
    task_metric_mean: float
    task_metric_std: float
    falls: int
    style: dict[str, float]  # feature -> mean over every visited state


@dataclass
class DemoReport:
    export_dir: Path
    character: str
    env_id: str | None
    task_metric_name: str
    episodes: int
    seed: int
    blocked: bool
    rows: list[SkillRow] = field(default_factory=list)
    gif: Path | None = None
    gif_bytes: int = 0
    gif_seconds: float = 0.0


def run_demo(
    export_dir: Path,
    episodes: int = 3,
    gif: Path | None = None,
    blocked: bool = False,
    seed: int = 0,
    threads: int = 1,
) -> DemoReport:
    """Roll out every skill of ``export_dir`` for ``episodes`` episodes (same seeds for all)."""
    skills = SkillSet.load(export_dir, threads=threads)
    character = skills.env_name
    if character is None:
        raise UserError(
            f"{export_dir}: exported from a game's own data (env.name is empty), so there is "
            "no simulator to run it in; load it with npcskills.runtime in the game instead"
        )
    cls = character_class(character)
    if blocked and character != "runner":
        raise UserError(f"--blocked: only the runner has a blocker (this export is {character})")
    if gif is not None:
        ensure_writable(gif)
    env_kwargs = {"blocked": True} if blocked else None
    style = list(cls.style_features)  # of the character's observation, what rollouts record
    report = DemoReport(export_dir, character, skills.skills[0].env_id, cls.task_metric_name,
                        episodes, seed, blocked, gif=gif)
    clips = []
    for policy in skills:
        assert policy.skill_index is not None
        rollouts = run_episodes(character, policy, episodes, seed, env_kwargs)
        metrics = np.array([e.task_metric for e in rollouts])  # (episodes,)
        report.rows.append(SkillRow(
            skill=policy.skill_index,
            task_metric_mean=float(metrics.mean()),
            task_metric_std=float(metrics.std()),
            falls=sum(e.fell for e in rollouts),
            style=feature_means(rollouts, cls.observation_names, style),
        ))
        if gif is not None:  # episode 0 again, with pictures (the same seed: the same episode)
            every = max(1, round(1.0 / (cls.control_dt * GIF_FPS)))
            shown = run_episodes(character, policy, 1, seed, env_kwargs, render=True,
                                 frame_every=every, max_frames=int(MAX_GIF_SECONDS * GIF_FPS))
            clips.append(shown[0].frames)
    if gif is not None:
        data = gif_bytes(side_by_side(clips, [f"skill {row.skill}" for row in report.rows]),
                         keep_size=True)
        atomic_write_bytes(gif, data)
        report.gif_bytes, report.gif_seconds = len(data), _gif_seconds(data)
    return report


def _gif_seconds(data: bytes) -> float:
    with Image.open(io.BytesIO(data)) as image:
        total = 0
        for index in range(getattr(image, "n_frames", 1)):
            image.seek(index)
            total += int(image.info.get("duration", 0))
    return total / 1000.0


def format_table(report: DemoReport) -> str:
    """One row per skill: task metric (mean +- std over episodes), falls, style features."""
    names = list(report.rows[0].style) if report.rows else []
    head = ["skill", report.task_metric_name, "falls", *(f"mean {n}" for n in names)]
    rows = [head] + [
        [
            str(r.skill),
            f"{r.task_metric_mean:.3f} +- {r.task_metric_std:.3f}",
            f"{r.falls}/{report.episodes}",
            *(f"{r.style[n]:.3f}" for n in names),
        ]
        for r in report.rows
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    setting = ", blocked" if report.blocked else ""
    title = (f"{report.character} ({report.env_id}) through onnxruntime: {report.episodes} "
             f"episode(s) per skill, seed {report.seed}{setting}")
    return "\n".join([title] + ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows])
