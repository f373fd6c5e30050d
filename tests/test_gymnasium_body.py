"""benchmarks/gymnasium_body.py on tiny sizes: Gymnasium's HalfCheetah-v5 from files.

The files it writes load through the project's own loaders as a game's data (``env: null``),
and its driver runs the exported assets through onnxruntime reading only their metadata: a
policy that reads a reordered subset of the observation over two frames gets exactly the
columns the metadata names, stacked as docs/asset-format.md says.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import yaml
from benchmark_import import benchmarks_importable

from npcskills.data.dataset import OfflineDataset
from npcskills.data.traces import ExpertTraces

with benchmarks_importable():
    import gymnasium_body as gb


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("cheetah")
    args = gb.parse(["--quick", "--out", str(out), "--history", "2",
                     "--policy-features", "vx", "rooty", "rootz", "--algorithms", "doi",
                     "--set", "disdain_heads=2"])
    return out, gb.run(args)


def test_files_are_a_games_data_in_the_documented_formats(quick: tuple[Path, dict]) -> None:
    out, result = quick
    data = OfflineDataset.load(out / "offline.npz")
    assert data.metadata.env is None
    assert data.metadata.observation_names == gb.OBS_NAMES
    assert data.metadata.action_names == ("bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")
    assert data.num_episodes == 4 and data.size == 4 * 20
    assert data.timeouts.sum() == 4 and not data.terminals.any()
    traces = ExpertTraces.load(out / "expert.npz")
    assert traces.feature_names == gb.OBS_NAMES and traces.num_episodes == 2
    assert traces.observations.shape == (2 * 21, 17)  # every state, the last included
    with np.load(out / "expert.npz", allow_pickle=False) as raw:
        assert "actions" not in raw.files  # states only
    # the traces are the expert's gait, replayed from the same seed
    env = gb.make_env(20)
    expert, _, _ = gb.search_expert(env, 3, 20)
    again = gb.rollout(env, gb.TRACE_SEED0, 20, expert)
    np.testing.assert_allclose(traces.observations[:21], again.states, atol=1e-6)
    assert result["expert"]["gait"] == expert.to_json()
    assert set(result["algorithms"]) == {"doi"} and len(result["algorithms"]["doi"]["skills"]) == 3
    # --set reaches the trainer as `npcskills train --set` would give it
    trained = yaml.safe_load((out / "run-doi" / "config.yaml").read_text())
    assert trained["loop"]["discriminator_heads"] == 2
    assert trained["ratios"]["gradient_penalty"] == 0.0


def test_a_bad_set_is_refused_before_any_work(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        gb.parse(["--quick", "--set", "no_equals_sign"])
    assert "--set expects key=value" in capsys.readouterr().err


def test_driver_reads_only_the_assets_metadata(quick: tuple[Path, dict]) -> None:
    out, _ = quick
    export_dir = out / "run-doi" / "onnx"
    env = gb.make_env(20)
    episodes = gb.drive(export_dir, env, [gb.EVAL_SEED0], 5)
    assert len(episodes) == 3
    episode = episodes[1][0]
    assert episode.states.shape == (6, 17) and episode.actions.shape == (5, 6)
    # by hand: skill 1's asset on [zeros, frame_0], [frame_0, frame_1], ... of vx, rooty, rootz
    session = ort.InferenceSession(str(export_dir / "skill_1.onnx"))
    meta = session.get_modelmeta().custom_metadata_map
    assert meta["obs.history"] == "2" and "rootz@t-1" in meta["obs.names"]
    frames = episode.states[:5][:, [gb.OBS_NAMES.index(n) for n in ("vx", "rooty", "rootz")]]
    older = np.vstack([np.zeros((1, 3)), frames[:-1]])
    stacked = np.hstack([older, frames]).astype(np.float32)  # (5, 6): oldest frame first
    name = session.get_inputs()[0].name
    by_hand = session.run(None, {name: stacked})[0]
    np.testing.assert_allclose(episode.actions, by_hand[:, :6], atol=1e-6)
    assert len(set(np.round(episode.actions[:, 0], 6))) > 1  # the states moved the policy


def test_names_outside_the_observation_are_refused() -> None:
    with pytest.raises(SystemExit) as exc:
        gb.parse(["--diversity-features", "torso_height"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        gb.parse(["--styles", "-1"])
    assert exc.value.code == 2


def test_style_variants_keep_the_experts_rhythm_and_pace_and_shift_its_posture() -> None:
    steps = 40
    env = gb.make_env(steps)
    expert, draws, _ = gb.search_expert(env, 3, steps)
    styles = gb.style_variants(env, expert, 2, steps)
    assert len(styles) == 2 and styles[0] != styles[1]
    posture = [gb.OBS_NAMES.index("rootz"), gb.PITCH]

    def slowest(gait: gb.Gait) -> tuple[float, np.ndarray]:
        runs = [gb.rollout(env, s, steps, gait, noise, np.random.default_rng(s))
                for s in gb.SEARCH_RESETS for noise in (0.0, gb.STYLE_CHECK_NOISE)]  # by hand
        assert not any(gb.flipped(e) for e in runs)
        return min(e.speed for e in runs), runs[0].states[:, posture].mean(axis=0)

    pace, home = slowest(expert)
    for style in styles:
        assert (style.freq, style.amp, style.phase) == (expert.freq, expert.amp, expert.phase)
        assert style.bias != expert.bias
        speed, where = slowest(style)
        assert speed >= gb.STYLE_PACE * pace
        assert not np.allclose(where, home)
    episodes, kinds = gb.offline_episodes(env, expert, draws, 20, steps, styles=styles)
    assert kinds.count("style") == 3 and len(episodes) == 20
    assert kinds.count("random_gait") == 7 - 3  # the styles come out of the random gaits' 35%
    assert gb.offline_episodes(env, expert, draws, 20, steps)[1].count("random_gait") == 7
    assert gb.style_variants(env, expert, 0, steps) == []
