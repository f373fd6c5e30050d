"""``npcskills record``: a live session (SDL's dummy video driver, keys posted as pygame
events), its replay from the input log, Esc, closing the window, and bad logs."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from npcskills.data.inputlog import InputLog, LoggedEpisode, log_path_for
from npcskills.data.traces import ExpertTraces
from npcskills.errors import UserError
from npcskills.record import EpisodeSim, record

pygame = pytest.importorskip("pygame", reason="the [record] extra (pygame-ce) is not installed")

Run = Callable[..., tuple[int, str, str]]
Script = dict[int, list[tuple[str, str]]]  # frame -> [(event, key name)]


@pytest.fixture(autouse=True)
def headless(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("PYGAME_HIDE_SUPPORT_PROMPT", "1")


def player(script: Script) -> Callable[[int], None]:
    """Posts the scripted events before the frames they are listed at."""

    def before_step(frame: int) -> None:
        for kind, key in script.get(frame, []):
            if kind == "quit":
                pygame.event.post(pygame.event.Event(pygame.QUIT))
            else:
                event = pygame.KEYDOWN if kind == "down" else pygame.KEYUP
                code = pygame.key.key_code(key)
                pygame.event.post(pygame.event.Event(event, key=code))

    return before_step


def play(out: Path, script: Script, episodes: int, seed: int = 4) -> InputLog:
    session, log = record(
        "runner", out, episodes, seed, None, realtime=False, before_step=player(script)
    )
    return session.log


# Episode 0: right+up held, up released at frame 8, kept by Enter at frame 25 (25 steps).
# Episode 1 starts at frame 26: left held, kept by Enter at frame 40.
TWO_EPISODES: Script = {
    0: [("down", "right"), ("down", "up")],
    8: [("up", "up")],
    25: [("down", "return")],
    26: [("up", "right"), ("up", "return"), ("down", "left")],
    40: [("down", "return")],
}


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_replayed_input_log_gives_byte_identical_traces(
    tmp_path: Path, run_cli: Run, suffix: str
) -> None:
    out = tmp_path / f"me{suffix}"
    log = play(out, TWO_EPISODES, episodes=2)
    assert [len(e.steps) for e in log.episodes] == [25, 14]
    assert [e.end for e in log.episodes] == ["finished", "finished"]
    assert log.episodes[0].steps[0] == (1.0, 1.0) and log.episodes[0].steps[8] == (1.0, 0.0)
    recorded = out.read_bytes()
    traces = ExpertTraces.load(out)
    assert traces.num_episodes == 2 and len(traces.observations) == 25 + 1 + 14 + 1
    # the player pushed right, then left: the states show it
    first = traces.observations[traces.episode_ids == 0]
    second = traces.observations[traces.episode_ids == 1]
    assert first[-1, 0] > first[0, 0] + 0.5 and first[-1, 1] > first[0, 1]
    assert second[-1, 2] < 0.0
    out.unlink()
    code, stdout, stderr = run_cli(
        "record", "runner", "-o", str(out), "--inputs", str(log_path_for(out))
    )
    assert code == 0, stderr
    assert out.read_bytes() == recorded


def test_esc_discards_the_episode_being_played(tmp_path: Path) -> None:
    out = tmp_path / "me.csv"
    script: Script = {
        0: [("down", "right")],
        5: [("down", "escape")],  # episode 0 thrown away after 5 steps
        6: [("up", "escape")],
        12: [("down", "return")],  # episode 1 kept after 6 steps
        13: [("up", "return")],
        20: [("down", "return")],  # episode 2 kept after 7 steps
    }
    log = play(out, script, episodes=2)
    assert log.discarded == (0,)
    assert [e.index for e in log.episodes] == [1, 2]
    assert [len(e.steps) for e in log.episodes] == [6, 7]
    traces = ExpertTraces.load(out)
    assert sorted(set(traces.episode_ids.tolist())) == [1, 2]
    # episode 1 is the episode of index 1, untouched by the discarded one before it
    sim = EpisodeSim("runner", render=False)
    rows = [sim.reset(4, 1)] + [sim.step(a)[0] for a in log.episodes[0].steps]
    np.testing.assert_array_equal(traces.observations[traces.episode_ids == 1], np.stack(rows))


def test_closing_the_window_keeps_the_finished_episodes(tmp_path: Path) -> None:
    out = tmp_path / "me.npz"
    script: Script = {0: [("down", "down")], 10: [("down", "return")], 18: [("quit", "")]}
    log = play(out, script, episodes=5)
    assert [len(e.steps) for e in log.episodes] == [10]  # the unfinished second one dropped
    traces = ExpertTraces.load(out)
    assert traces.num_episodes == 1 and len(traces.observations) == 11
    assert traces.metadata["behaviour"] == "human" and traces.metadata["env"] == "runner"
    assert InputLog.load(log_path_for(out)) == log
    # closing before any episode is finished writes nothing
    empty = tmp_path / "none.csv"
    assert play(empty, {3: [("quit", "")]}, episodes=2).episodes == ()
    assert not empty.exists() and not log_path_for(empty).exists()


def test_the_time_limit_ends_an_episode(tmp_path: Path) -> None:
    log = play(tmp_path / "me.csv", {0: [("down", "right")]}, episodes=1)
    assert log.episodes[0].end == "time_limit" and len(log.episodes[0].steps) == 200


def _log(tmp_path: Path, character: str, steps: list[tuple[float, ...]], end: str) -> Path:
    sim = EpisodeSim(character, render=False)
    names = tuple(a.name for a in sim.steering.axes)
    sim.close()
    log = InputLog(
        character, 2, sim.unwrapped.control_dt, names, (LoggedEpisode(0, end, tuple(steps)),)
    )
    path = tmp_path / f"{character}.inputs.json"
    log.save(path)
    return path


@pytest.mark.parametrize("character", ["walker", "quadruped"])
def test_gait_steering_replays_exactly_and_steers(
    tmp_path: Path, run_cli: Run, character: str
) -> None:
    """Axes held for 1.6 s: speed up and taller, then lower; walker steps higher, the
    quadruped turns left. Two replays give the same bytes, and the states follow the axes."""
    steps = [(1.0, 1.0, 1.0)] * 40 + [(0.0, -1.0, 1.0)] * 40
    path = _log(tmp_path, character, steps, "finished")
    outs = [tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"]
    for out in outs[:2]:
        code, _, stderr = run_cli("record", character, "-o", str(out), "--inputs", str(path))
        assert code == 0, stderr
    assert outs[0].read_bytes() == outs[1].read_bytes()
    plain = _log(tmp_path, character, [(0.0, 0.0, 0.0)] * 80, "finished")
    assert run_cli("record", character, "-o", str(outs[2]), "--inputs", str(plain))[0] == 0
    steered, neutral = (ExpertTraces.load(o) for o in (outs[0], outs[2]))
    height = "torso_height" if character == "walker" else "base_height"

    def change(name: str, rows: slice) -> float:
        return float(
            np.mean(steered.columns([name])[rows]) - np.mean(neutral.columns([name])[rows])
        )

    tall, low = change(height, slice(25, 41)), change(height, slice(65, None))
    assert tall > 0.01 and low < -0.01, (tall, low)
    if character == "quadruped":  # turning left: a positive yaw rate
        assert change("yaw_rate", slice(10, None)) > 0.1


BAD_LOGS: list[tuple[str, Callable[[dict], None], str]] = [
    ("value", lambda b: b["episodes"][0]["steps"][3].__setitem__(0, 1.5), "steps[3]"),
    ("nan", lambda b: b["episodes"][0]["steps"][1].__setitem__(1, "x"), "steps[1]"),
    ("width", lambda b: b["episodes"][0]["steps"][2].append(0.0), "steps[2]"),
    ("character", lambda b: b.__setitem__("character", "robot"), "'character'"),
    ("seed", lambda b: b.__setitem__("seed", -1), "'seed'"),
    ("dt", lambda b: b.__setitem__("control_dt", 0.02), "'control_dt'"),
    ("unknown", lambda b: b.__setitem__("extra", 1), "'extra'"),
    ("long", lambda b: b["episodes"][0].__setitem__("steps", [[0, 0]] * 201), "1 to 200"),
    ("end", lambda b: b["episodes"][0].__setitem__("end", "time_limit"), "re-simulated"),
    ("version", lambda b: b.__setitem__("version", 2), "'version'"),
]


@pytest.mark.parametrize("case", BAD_LOGS, ids=[c[0] for c in BAD_LOGS])
def test_a_bad_input_log_is_one_line_exit_2(
    tmp_path: Path, run_cli: Run, case: tuple[str, Callable[[dict], None], str]
) -> None:
    _, spoil, expected = case
    path = _log(tmp_path, "runner", [(1.0, 0.0)] * 10, "finished")
    body = json.loads(path.read_text())
    spoil(body)
    path.write_text(json.dumps(body))
    out = tmp_path / "t.csv"
    code, stdout, stderr = run_cli("record", "runner", "-o", str(out), "--inputs", str(path))
    assert code == 2
    assert len(stderr.strip().splitlines()) == 1 and expected in stderr, stderr
    assert str(path) in stderr and not out.exists()


def test_replay_options_must_match_the_log(tmp_path: Path, run_cli: Run) -> None:
    path = _log(tmp_path, "runner", [(1.0, 0.0)] * 10, "finished")
    out = tmp_path / "t.csv"
    for args, expected in (
        (["--seed", "3"], "--seed 2"),
        (["--episodes", "4"], "holds 1 episodes"),
    ):
        code, _, stderr = run_cli("record", "runner", "-o", str(out), "--inputs", str(path), *args)
        assert code == 2 and expected in stderr, stderr
    code, _, stderr = run_cli("record", "walker", "-o", str(out), "--inputs", str(path))
    assert code == 2 and "of the runner" in stderr
    code, _, stderr = run_cli(
        "record", "runner", "-o", str(tmp_path / "t.txt"), "--inputs", str(path)
    )
    assert code == 2 and ".csv or .npz" in stderr


# -- issue 27: no session without a display; an earlier session kept ----------------------------
def test_without_a_display_record_refuses_in_one_line_naming_inputs(
    tmp_path: Path, run_cli: Run, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With no display SDL fell back to a driver that shows nothing: the session "played"
    10 s of zero input to the time limit, exit 0, and wrote it as the player's traces."""
    for name in ("SDL_VIDEODRIVER", "DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    out = tmp_path / "p.csv"
    code, _, err = run_cli("record", "runner", "-o", str(out), "--episodes", "1")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "no display" in err and "--inputs" in err
    monkeypatch.setenv("DISPLAY", ":93")  # set, but no X server there: SDL falls back
    code, _, err = run_cli("record", "runner", "-o", str(out), "--episodes", "1")
    assert code == 2 and "--inputs" in err.strip().splitlines()[-1], err
    assert not out.exists() and not log_path_for(out).exists()


def test_an_earlier_session_is_never_replaced_without_force(tmp_path: Path, run_cli: Run) -> None:
    out = tmp_path / "me.csv"
    play(out, {0: [("down", "right")], 5: [("down", "return")]}, episodes=1)
    before = {p: p.read_bytes() for p in (out, log_path_for(out))}
    again = {0: [("down", "left")], 7: [("down", "return")]}
    with pytest.raises(UserError, match="already exists .* --force"):
        play(out, again, episodes=1)
    code, _, err = run_cli("record", "runner", "-o", str(out), "--inputs", str(log_path_for(out)))
    assert code == 2 and "already exists" in err and "--force" in err, err
    assert {p: p.read_bytes() for p in before} == before
    log = record("runner", out, 1, 4, None, True, realtime=False, before_step=player(again))[0]
    assert [len(e.steps) for e in log.log.episodes] == [7]  # --force: the new session
    assert out.read_bytes() != before[out]
