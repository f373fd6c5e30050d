"""``npcskills record``: a person plays a character in a window; its states become expert traces.

The runner is driven directly (arrows/WASD or a stick); the walker and the quadruped are
steered through their scripted gait (``npcskills.behaviours.steering``). Every control step's
axes go into an input log (``npcskills.data.inputlog``) written beside the traces, and
``--inputs FILE`` re-simulates a session from its log alone, without a window: the same
seeds (``SeedSequence([seed, episode])``, as in ``npcskills collect``), the same axes, the
same code, so the same bytes.

Keys: Esc (gamepad B) discards the episode being played and starts the next one; Enter
(gamepad Start) ends it early and keeps it; closing the window (gamepad Back) ends the
session: the finished episodes are kept and written, the unfinished one is dropped.

A live session needs a display: where SDL finds none and falls back to a video driver that
shows nothing (``dummy``, ``offscreen``), it is refused in one line naming ``--inputs``
(a session "played" there is the time limit of zero input). The traces and the input log
of an earlier session are never replaced without ``--force``.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import npcskills
from npcskills import envs
from npcskills.behaviours.steering import STEERING, Axis, quantize
from npcskills.data.collect import episode_seeds
from npcskills.data.inputlog import MAX_EPISODES, MAX_SEED, InputLog, LoggedEpisode, log_path_for
from npcskills.data.traces import ExpertTraces
from npcskills.envs.base import CharacterEnv, Obs
from npcskills.errors import UserError
from npcskills.fileio import ensure_writable

BEHAVIOUR = "human"
"""The traces' ``metadata.behaviour``."""
PAD_DEADZONE = 0.15
PAD_DISCARD, PAD_CLOSE, PAD_FINISH = 1, 6, 7  # B, Back, Start on an Xbox-layout pad
WIDTH = 640
LINE = 18  # px per text line
DRAW_HZ = 25.0
"""Frames drawn per second at most: the walker and the quadruped step at 50 Hz, and a MuJoCo
frame costs more than a step's time on 2 shared cores (measured:
docs/results/2026-12-14-engine-side-timings.md), so every other step is drawn."""
STATUS_LINES = 3
HEADLESS_DRIVERS = ("dummy", "offscreen")
"""SDL video drivers that show nothing: a live session on one is refused, unless the user
asked for it by name (``SDL_VIDEODRIVER``; the tests do, and post their keys)."""


@dataclass(frozen=True)
class Session:
    """What a session produced: its kept episodes' states and its input log."""

    states: list[np.ndarray]  # per kept episode, (T + 1, D)
    log: InputLog


class EpisodeSim:
    """One character and its steering; the single code path of live play and replay."""

    def __init__(self, character: str, render: bool) -> None:
        self.character = character
        self.env = envs.make(character, render_mode="rgb_array" if render else None)
        unwrapped = self.env.unwrapped
        assert isinstance(unwrapped, CharacterEnv)
        self.unwrapped = unwrapped
        self.steering = STEERING[character]()
        self.steps = 0

    def reset(self, seed: int, index: int) -> Obs:
        env_seed, rng = episode_seeds(seed, index)
        obs, _ = self.env.reset(seed=env_seed)
        self.steering.start(self.unwrapped, rng)
        self.steps = 0
        self._obs: Obs = np.asarray(obs, dtype=np.float32)
        return self._obs

    def step(self, axes: tuple[float, ...]) -> tuple[Obs, str | None]:
        """Advance one control step; the end of the episode ('fall', 'time_limit') or None."""
        action = self.steering.act(self._obs, axes)
        obs, _, terminated, truncated, _ = self.env.step(action)
        self._obs = obs
        self.steps += 1
        return obs, "fall" if terminated else "time_limit" if truncated else None

    def picture(self) -> np.ndarray:
        frame = self.env.render()
        assert isinstance(frame, np.ndarray), "EpisodeSim(render=True) draws frames"
        return frame

    def close(self) -> None:
        self.env.close()


def check_options(episodes: int | None, seed: int | None) -> None:
    if episodes is not None and not 1 <= episodes <= MAX_EPISODES:
        raise UserError(f"--episodes must be in [1, {MAX_EPISODES}], got {episodes}")
    if seed is not None and not 0 <= seed <= MAX_SEED:
        raise UserError(f"--seed must be in [0, {MAX_SEED}], got {seed}")


def replay(character: str, inputs: Path, episodes: int | None, seed: int | None) -> Session:
    """Re-simulate a session from its input log (no window, no pygame)."""
    check_options(episodes, seed)
    log = InputLog.load(inputs)
    if log.character != character:
        raise UserError(f"{inputs}: the log is of the {log.character}, not the {character}")
    if seed is not None and seed != log.seed:
        raise UserError(f"{inputs}: the log was recorded with --seed {log.seed}, not {seed}")
    if episodes is not None and episodes != len(log.episodes):
        raise UserError(f"{inputs}: the log holds {len(log.episodes)} episodes, not {episodes}")
    sim = EpisodeSim(character, render=False)
    states: list[np.ndarray] = []
    try:
        for i, episode in enumerate(log.episodes):
            rows = [sim.reset(log.seed, episode.index)]
            end: str | None = None
            for t, axes in enumerate(episode.steps):
                if end is not None:
                    raise UserError(
                        f"{inputs}: episodes[{i}] ends by '{end}' at step {t}, but the log "
                        f"goes on to step {len(episode.steps)}"
                    )
                obs, end = sim.step(axes)
                rows.append(obs)
            if (end or "finished") != episode.end:
                raise UserError(
                    f"{inputs}: episodes[{i}].end is '{episode.end}', the re-simulated "
                    f"episode ended by '{end or 'finished'}'"
                )
            states.append(np.stack(rows))
    finally:
        sim.close()
    return Session(states, log)


def write(session: Session, out: Path, log_out: Path | None) -> ExpertTraces:
    """The traces (and the input log, when ``log_out``), each written atomically and the
    traces read back through the loader's checks."""
    character = session.log.character
    cls = envs.character_class(character)
    ids = np.concatenate(
        [
            np.full(len(s), e.index, dtype=np.int64)
            for s, e in zip(session.states, session.log.episodes)
        ]
    )
    traces = ExpertTraces.from_arrays(
        np.concatenate(session.states),
        cls.observation_names,
        ids,
        {
            "env": character,
            "env_id": envs.env_id(character),
            "control_dt": cls.control_dt,
            "behaviour": BEHAVIOUR,
            "seed": session.log.seed,
            "npcskills_version": npcskills.__version__,
        },
        where=str(out),
    )
    traces.save(out)
    ExpertTraces.load(out)  # the file as a reader will see it
    if log_out is not None:
        session.log.save(log_out)
    return traces


# -- live play ---------------------------------------------------------------------------------
def _pygame() -> Any:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no banner on stdout
    try:
        import pygame
    except ImportError:
        raise UserError(
            "npcskills record needs pygame-ce: pip install 'npcskills[record]'"
        ) from None
    return pygame


class Controls:
    """The player's keys and gamepad, read from pygame's events (held keys are tracked from
    KEYDOWN/KEYUP, so posted events drive it the same way as a keyboard)."""

    def __init__(self, pygame: Any, axes: tuple[Axis, ...]) -> None:
        self._pg = pygame
        self._axes = axes
        self._held: set[str] = set()
        self._pads: dict[int, Any] = {}

    def poll(self) -> tuple[str | None, tuple[float, ...]]:
        """('close' | 'discard' | 'finish' | None, this step's axes)."""
        pg = self._pg
        command: str | None = None
        for event in pg.event.get():
            if event.type == pg.QUIT:
                command = "close"
            elif event.type == pg.KEYDOWN:
                name = pg.key.name(event.key)
                if name == "escape":
                    command = command or "discard"
                elif name in ("return", "enter"):
                    command = command or "finish"
                self._held.add(name)
            elif event.type == pg.KEYUP:
                self._held.discard(pg.key.name(event.key))
            elif event.type == getattr(pg, "WINDOWFOCUSLOST", -1):
                self._held.clear()
            elif event.type == pg.JOYDEVICEADDED:
                pad = pg.joystick.Joystick(event.device_index)
                self._pads[pad.get_instance_id()] = pad
            elif event.type == pg.JOYDEVICEREMOVED:
                self._pads.pop(event.instance_id, None)
            elif event.type == pg.JOYBUTTONDOWN:
                button = {PAD_DISCARD: "discard", PAD_FINISH: "finish", PAD_CLOSE: "close"}
                command = command or button.get(event.button)
        return command, tuple(self._axis(a) for a in self._axes)

    def _axis(self, axis: Axis) -> float:
        keys = float(any(k in self._held for k in axis.keys_up)) - float(
            any(k in self._held for k in axis.keys_down)
        )
        pad = 0.0
        for joystick in self._pads.values():
            if axis.pad_axis < joystick.get_numaxes():
                v = axis.pad_sign * float(joystick.get_axis(axis.pad_axis))
                pad += v if abs(v) > PAD_DEADZONE else 0.0
        return quantize(keys + pad)


def key_help(axes: tuple[Axis, ...]) -> list[str]:
    lines = [
        f"{'/'.join(a.keys_up)} | {'/'.join(a.keys_down)}: {a.name} ({a.meaning})" for a in axes
    ]
    lines.append("Enter: keep episode now   Esc: discard episode   close window: save and quit")
    return lines


class Window:
    """The record window: the character's frame and, below it, the clock, counts and keys."""

    def __init__(self, pygame: Any, character: str, axes: tuple[Axis, ...]) -> None:
        self._pg = pygame
        try:
            pygame.display.init()
            pygame.font.init()
            pygame.joystick.init()
            self._screen = pygame.display.set_mode((WIDTH, 480))
        except pygame.error as exc:
            raise UserError(
                f"npcskills record: cannot open a window ({exc}); replay a session headless "
                "with --inputs FILE"
            ) from None
        driver = pygame.display.get_driver()
        asked = os.environ.get("SDL_VIDEODRIVER", "").strip().lower()
        if driver in HEADLESS_DRIVERS and asked != driver:
            pygame.quit()
            raise UserError(
                f"npcskills record: no display to play on (SDL fell back to its '{driver}' "
                "video driver, which shows nothing); record where there is a screen, or "
                "replay a session headless with --inputs FILE"
            )
        pygame.display.set_caption(f"npcskills record {character}")
        self._font = pygame.font.Font(None, 22)
        self._keys = key_help(axes)
        self._hud = 12 + LINE * (STATUS_LINES + len(self._keys))
        self._sized = False

    def draw(self, frame: np.ndarray, lines: list[str]) -> None:
        pg = self._pg
        h, w = frame.shape[:2]
        height = round(h * WIDTH / w)
        if not self._sized:  # the first frame fixes the window's size
            self._screen = pg.display.set_mode((WIDTH, height + self._hud))
            self._sized = True
        image = pg.image.frombuffer(np.ascontiguousarray(frame).tobytes(), (w, h), "RGB")
        self._screen.fill((30, 30, 34))
        self._screen.blit(pg.transform.smoothscale(image, (WIDTH, height)), (0, 0))
        y = height + 6
        for i, text in enumerate([*lines, *self._keys]):
            color = (250, 250, 250) if i < len(lines) else (170, 190, 210)
            self._screen.blit(self._font.render(text, True, color), (10, y))
            y += LINE
        pg.display.flip()


def check_display() -> None:
    """Refuse a live session where there is no display, before SDL starts (it prints its
    own complaints, then falls back to a driver that shows nothing): on Linux and the BSDs
    one of DISPLAY (X11) or WAYLAND_DISPLAY must be set, unless ``SDL_VIDEODRIVER`` names a
    driver. The driver SDL picks is checked again when the window opens (:class:`Window`)."""
    if os.environ.get("SDL_VIDEODRIVER") or sys.platform in ("win32", "darwin"):
        return
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UserError(
            "npcskills record: no display to play on (neither DISPLAY nor WAYLAND_DISPLAY is "
            "set); record where there is a screen, or replay a session headless with "
            "--inputs FILE"
        )


def play(
    character: str,
    episodes: int,
    seed: int,
    realtime: bool = True,
    before_step: Callable[[int], None] | None = None,
) -> Session:
    """A live session: ``episodes`` kept episodes, or fewer if the window is closed.

    ``before_step(frame)`` runs before each step's events are read (tests post events there);
    ``realtime=False`` does not wait for the control rate.
    """
    check_options(episodes, seed)
    check_display()
    pg = _pygame()
    sim = EpisodeSim(character, render=True)
    axes = sim.steering.axes
    window = Window(pg, character, axes)
    live = _LiveSession(sim, window, Controls(pg, axes), pg.time.Clock(), character, episodes,
                        seed, realtime, before_step)
    index = 0
    try:
        while len(live.kept) < episodes and not live.closed:
            live.play_episode(index)
            index += 1
    finally:
        sim.close()
        pg.quit()
    log = InputLog(
        character,
        seed,
        sim.unwrapped.control_dt,
        tuple(a.name for a in axes),
        tuple(live.kept),
        tuple(live.discarded),
    )
    return Session(live.states, log)


class _LiveSession:
    """The episodes of one live session so far: kept (with their states), discarded, and
    whether the window was closed; ``frame`` counts the events read, across episodes."""

    def __init__(
        self,
        sim: EpisodeSim,
        window: Window,
        controls: Controls,
        clock: Any,
        character: str,
        episodes: int,
        seed: int,
        realtime: bool,
        before_step: Callable[[int], None] | None,
    ) -> None:
        self.sim, self.window, self.controls, self.clock = sim, window, controls, clock
        self.character, self.episodes, self.seed = character, episodes, seed
        self.realtime, self.before_step = realtime, before_step
        limit = sim.env.spec.max_episode_steps if sim.env.spec else None
        self.seconds = (limit or 0) * sim.unwrapped.control_dt
        self.draw_every = max(1, math.ceil(1.0 / (sim.unwrapped.control_dt * DRAW_HZ)))
        self.kept: list[LoggedEpisode] = []
        self.states: list[np.ndarray] = []
        self.discarded: list[int] = []
        self.frame, self.closed = 0, False

    def play_episode(self, index: int) -> None:
        """Episode ``index`` until it ends, is kept early, discarded, or the window closes."""
        sim = self.sim
        rows = [sim.reset(self.seed, index)]
        steps: list[tuple[float, ...]] = []
        while True:
            if self.before_step is not None:
                self.before_step(self.frame)
            self.frame += 1
            command, values = self.controls.poll()
            if command == "close":
                self.closed = True
                return
            if command == "discard":
                self.discarded.append(index)
                return
            end = "finished" if command == "finish" and steps else None
            if end is None:
                obs, end = sim.step(values)
                rows.append(obs)
                steps.append(values)
            if end is not None or sim.steps % self.draw_every == 0:
                self.window.draw(sim.picture(), self._status(values))
            if self.realtime:
                self.clock.tick(1.0 / sim.unwrapped.control_dt)
            if end is not None:
                self.kept.append(LoggedEpisode(index, end, tuple(steps)))
                self.states.append(np.stack(rows))
                return

    def _status(self, values: tuple[float, ...]) -> list[str]:
        """The lines under the picture: the counts, the clock and the axes."""
        sim = self.sim
        return [
            f"{self.character}   episode {len(self.kept) + 1} of {self.episodes}   "
            f"kept {len(self.kept)}, discarded {len(self.discarded)}",
            f"time {sim.steps * sim.unwrapped.control_dt:5.2f} s of {self.seconds:.2f} s"
            f"   {sim.steering.status()}",
            "axes " + "  ".join(f"{a.name} {v:+.2f}" for a, v in zip(sim.steering.axes, values)),
        ]


def record(
    character: str,
    out: Path,
    episodes: int | None,
    seed: int | None,
    inputs: Path | None,
    force: bool = False,
    **live: Any,
) -> tuple[Session, Path | None]:
    """The command: a live session, or a replay of ``inputs``; writes what it kept.
    Files already there (an earlier session's traces or input log) are kept unless
    ``force``: a mistyped command must not replace a session that took a person minutes.

    Returns the session and where its input log went (None for a replay, whose log exists)."""
    envs.character_class(character)
    if out.suffix.lower() not in (".csv", ".npz"):
        raise UserError(f"{out}: the traces must end in .csv or .npz")
    log_out = None if inputs is not None else log_path_for(out)
    if log_out is not None and inputs is None and log_out.resolve() == out.resolve():
        raise UserError(f"{out}: the traces and the input log would be the same file")
    if not force:
        for path in (out, log_out):
            if path is not None and os.path.lexists(path):
                raise UserError(f"{path}: already exists (an earlier session?); give another "
                                "-o, or --force to replace it")
    ensure_writable(out)
    if inputs is not None:
        if inputs.resolve() == out.resolve():
            raise UserError(f"{out}: is the input log being replayed")
        session = replay(character, inputs, episodes, seed)
        write(session, out, None)
        return session, None
    assert log_out is not None
    ensure_writable(log_out)
    session = play(character, 5 if episodes is None else episodes, seed or 0, **live)
    if session.log.episodes:
        write(session, out, log_out)
        return session, log_out
    return session, None


def summary(session: Session) -> str:
    steps = sum(len(e.steps) for e in session.log.episodes)
    dt = session.log.control_dt
    return (
        f"{session.log.character}: {len(session.log.episodes)} episodes kept "
        f"({steps} steps, {steps * dt:.1f} s), {len(session.log.discarded)} discarded"
    )
