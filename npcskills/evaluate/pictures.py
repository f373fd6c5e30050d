"""Pictures of a run: GIFs of every skill, trajectories, style time series, training curves,
and how the skills' ratios split the offline data. Headless: matplotlib's object interface
(a ``Figure`` saved by its Agg canvas; no pyplot, so no global backend and no figure
registry) and Pillow; MuJoCo frames need ``MUJOCO_GL=egl`` (set by the CLI before mujoco is
imported)."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from numpy.typing import NDArray
from PIL import Image, ImageDraw

from npcskills.envs.runner import RunnerEnv
from npcskills.fileio import atomic_write_bytes

MAX_GIF_BYTES = 2 * 1024 * 1024
MAX_GIF_SECONDS = 10.0
GIF_FPS = 10
PANEL_WIDTH = 320
"""Pixels per panel of the side-by-side GIF: large enough to see a gait (every character
renders 320 wide, so its frames keep their own size)."""
PANEL_COLUMNS = 3
"""Panels per row of the side-by-side GIF: three rows of 320 px fit the report's page."""
Frame = NDArray[np.uint8]  # (H, W, 3)


def figure(rows: int = 1, cols: int = 1, figsize: tuple[float, float] = (7, 4.8),
           squeeze: bool = True) -> tuple[Figure, Any]:
    """A new figure and its axes (as pyplot's ``subplots``, without pyplot)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(rows, cols, squeeze=squeeze)


def gif_bytes(
    frames: Sequence[Frame],
    fps: int = GIF_FPS,
    max_bytes: int = MAX_GIF_BYTES,
    *,
    keep_size: bool = False,
) -> bytes:
    """Encode ``frames`` as a looping GIF of at most ``MAX_GIF_SECONDS`` and ``max_bytes``:
    frames past the length limit are dropped, then fewer frames per second are tried and,
    until the file fits, smaller frames, or with ``keep_size`` a shorter clip (the frame
    size never gives way: the side-by-side GIF's panels must stay large enough to see a
    gait)."""
    frames = list(frames)[: int(MAX_GIF_SECONDS * fps)]
    tries: list[tuple[float, int, float]]  # (scale, keep every step-th frame, length share)
    if keep_size:
        tries = [(1.0, step, 1.0) for step in (1, 2, 3)]
        tries += [(1.0, 3, share) for share in (0.75, 0.5, 0.35, 0.25, 0.15, 0.1)]
    else:
        tries = [(scale, step, 1.0) for scale in (1.0, 0.75, 0.5, 0.35, 0.25)
                 for step in (1, 2, 3)]
    data = b""
    for scale, step, share in tries:
        kept = frames[: max(1, int(round(len(frames) * share)))]
        data = _encode(kept[::step], scale, int(1000 * step / fps))
        if len(data) <= max_bytes:
            return data
    return data


def _encode(frames: Sequence[Frame], scale: float, duration_ms: int) -> bytes:
    images = [Image.fromarray(f) for f in frames]
    if scale < 1.0:
        size = (max(1, int(images[0].width * scale)), max(1, int(images[0].height * scale)))
        images = [im.resize(size, Image.Resampling.BILINEAR) for im in images]
    buffer = io.BytesIO()
    images[0].save(
        buffer,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=duration_ms,
        loop=0,
        optimize=True,
    )
    return buffer.getvalue()


def label(frame: Frame, text: str, color: tuple[int, int, int] = (0, 0, 0)) -> Frame:
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, 8 + 7 * len(text), 16), fill=(255, 255, 255))
    draw.text((4, 2), text, fill=color)
    return np.asarray(image)


def side_by_side(
    clips: Sequence[Sequence[Frame]],
    labels: Sequence[str],
    panel_width: int = PANEL_WIDTH,
    columns: int = PANEL_COLUMNS,
) -> list[Frame]:
    """One frame sequence with every clip in its own labelled panel, ``panel_width`` pixels
    wide (height in proportion), ``columns`` panels to a row (shorter clips hold their last
    frame; an unfilled cell of the last row stays white)."""
    length = max(len(c) for c in clips)
    columns = max(1, min(columns, len(clips)))
    rows = -(-len(clips) // columns)
    out = []
    for t in range(length):
        panels = []
        for clip, text in zip(clips, labels):
            image = Image.fromarray(clip[min(t, len(clip) - 1)])
            height = max(1, round(image.height * panel_width / image.width))
            if image.size != (panel_width, height):
                image = image.resize((panel_width, height), Image.Resampling.BILINEAR)
            panels.append(label(np.asarray(image), text))
        height = max(p.shape[0] for p in panels)
        grid = np.full((rows * height, columns * panel_width, 3), 255, dtype=np.uint8)
        for i, panel in enumerate(panels):
            r, c = divmod(i, columns)
            grid[r * height : r * height + panel.shape[0],
                 c * panel_width : (c + 1) * panel_width] = panel
        out.append(grid)
    return out


def _save_figure(fig: Any, path: Path) -> None:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    atomic_write_bytes(path, buffer.getvalue())


def colors(n: int) -> list[Any]:
    cmap = matplotlib.colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def runner_trajectories(
    expert: Sequence[NDArray[np.float32]],
    skills: Sequence[Sequence[NDArray[np.float32]]],
    path: Path,
    obstacles: Sequence[tuple[float, float, float]] = (),
    title: str = "",
) -> None:
    """Top-down paths: expert traces (x, y) in grey, every skill in its own colour."""
    fig, ax = figure(figsize=(7, 4.8))
    w, h = RunnerEnv.arena_size
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=2, color="#444"))
    ax.add_patch(Circle(RunnerEnv.goal_center, RunnerEnv.goal_radius, color="#9d9", alpha=0.6))
    for ox, oy, r in obstacles:
        ax.add_patch(Circle((ox, oy), r, color="#777"))
    for i, xy in enumerate(expert):
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            color="#999",
            lw=1,
            alpha=0.6,
            label="expert traces" if i == 0 else None,
        )
    for z, (episodes, c) in enumerate(zip(skills, colors(len(skills)))):
        for i, xy in enumerate(episodes):
            ax.plot(
                xy[:, 0],
                xy[:, 1],
                color=c,
                lw=1.5,
                alpha=0.8,
                label=f"skill {z}" if i == 0 else None,
            )
    ax.set_xlim(-0.2, w + 0.2)
    ax.set_ylim(-0.2, h + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or "runner: paths of every skill")
    ax.legend(loc="upper left", fontsize=8, ncol=2)
    _save_figure(fig, path)


def style_time_series(
    series: Sequence[Sequence[NDArray[np.float32]]],
    features: Sequence[str],
    dt: float,
    path: Path,
) -> None:
    """Per skill, each style feature over time (mean over episodes, as long as all last)."""
    fig, axes = figure(len(features), 1, figsize=(7, 2.4 * len(features)), squeeze=False)
    for z, (episodes, c) in enumerate(zip(series, colors(len(series)))):
        length = min(len(e) for e in episodes)
        mean = np.mean([e[:length] for e in episodes], axis=0)  # (T, F)
        t = np.arange(length) * dt
        for j in range(len(features)):
            axes[j, 0].plot(t, mean[:, j], color=c, label=f"skill {z}")
    for j, name in enumerate(features):
        axes[j, 0].set_ylabel(name)
    axes[-1, 0].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=8, ncol=5, loc="upper right")
    axes[0, 0].set_title("style features over time (mean over episodes)")
    _save_figure(fig, path)


def training_curves(lines: list[dict[str, float]], epsilon: float, path: Path) -> bool:
    """KL estimate per skill with the epsilon line, imitation weights, discriminator accuracies,
    from the rows of ``metrics.jsonl``. False when the run has no loop iterations to draw."""
    if not lines:
        return False
    skills = sum(1 for k in lines[0] if k.startswith("train/kl/"))
    it = [m["iteration"] for m in lines]
    fig, axes = figure(1, 3, figsize=(13, 3.4))
    for z, c in zip(range(skills), colors(skills)):
        axes[0].plot(it, [m[f"train/kl/{z}"] for m in lines], color=c, label=f"skill {z}")
        axes[1].plot(it, [m[f"train/imitation_weight/{z}"] for m in lines], color=c)
    axes[0].axhline(epsilon, color="k", ls="--", lw=1, label="epsilon")
    axes[0].set_title("KL estimate phi_z")
    axes[1].set_title("imitation weight sigma(mu_z)")
    for key, name in (
        ("train/skill_accuracy", "skill"),
        ("train/expert_accuracy", "expert vs offline"),
    ):
        axes[2].plot(it, [m[key] for m in lines], label=name)
    axes[2].set_title("discriminator accuracy")
    axes[2].set_ylim(0, 1.05)
    for ax in axes:
        ax.set_xlabel("outer iteration")
    axes[0].legend(fontsize=7)
    axes[2].legend(fontsize=7)
    _save_figure(fig, path)
    return True


def ratio_split(log_eta: NDArray[np.float32], path: Path, points: int = 3000) -> None:
    """Offline samples on the x-axis, grouped by the skill that weights them most, one line
    per skill's ratio: how the skills share out the data."""
    eta = np.exp(log_eta.astype(np.float64))  # (Z, N)
    owner = eta.argmax(axis=0)
    order = np.lexsort((-eta.max(axis=0), owner))
    pick = order[:: max(1, len(order) // points)]
    fig, ax = figure(figsize=(9, 3.2))
    for z, c in zip(range(len(eta)), colors(len(eta))):
        ax.plot(np.arange(len(pick)), eta[z, pick], color=c, lw=0.8, label=f"eta_{z}")
    bounds = np.flatnonzero(np.diff(owner[pick])) + 0.5
    for b in bounds:
        ax.axvline(b, color="#ccc", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("offline samples, grouped by the skill that weights them most")
    ax.set_ylabel("ratio eta_z")
    ax.legend(fontsize=7, ncol=len(eta))
    _save_figure(fig, path)
