"""The memory-mapped dataset form (a folder of .npy arrays + metadata.json): round trip,
the same checks as the .npz form, and the same training result."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

from npcskills.data.dataset import OfflineDataset
from npcskills.errors import UserError
from npcskills.train.rows import Rows, scaled

ARRAYS = ("observations", "actions", "next_observations", "terminals", "timeouts", "episode_ids")


def test_round_trip_memory_maps_every_array(runner_dataset: OfflineDataset, tmp_path: Path) -> None:
    runner_dataset.save(tmp_path / "data")  # no suffix: the folder form
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == sorted(
        [f"{k}.npy" for k in ARRAYS] + ["metadata.json"]
    )
    loaded = OfflineDataset.load(tmp_path / "data")
    for key in ARRAYS:
        value = getattr(loaded, key)
        np.testing.assert_array_equal(value, getattr(runner_dataset, key))
    assert isinstance(loaded.observations, np.memmap)  # not read into memory
    assert not loaded.observations.flags.writeable
    assert loaded.metadata == runner_dataset.metadata


def test_collect_writes_the_folder_when_out_has_no_suffix(run_cli: Any, tmp_path: Path) -> None:
    code, out, err = run_cli(
        "collect", "runner", "-o", str(tmp_path / "big"), "--episodes", "2", "--quiet"
    )
    assert code == 0, err
    assert OfflineDataset.load(tmp_path / "big").size == 400
    code, _, err = run_cli("collect", "runner", "-o", str(tmp_path / "x.bin"), "--quiet")
    assert code == 2 and "no suffix" in err


def _folder_with(dataset: OfflineDataset, path: Path, **changes: Any) -> Path:
    dataset.save(path)
    for key, value in changes.items():
        (path / f"{key}.npy").unlink()
        np.save(path / f"{key}.npy", value)
    return path


def test_folder_checks_name_the_same_row_as_the_npz(
    runner_dataset: OfflineDataset, tmp_path: Path
) -> None:
    obs = np.array(runner_dataset.observations)
    obs[70_001 % len(obs), 2] = np.nan
    messages = []
    for path in (tmp_path / "bad", tmp_path / "bad.npz"):
        if path.suffix:
            arrays = {k: getattr(runner_dataset, k) for k in ARRAYS} | {"observations": obs}
            from npcskills.data.npz import write_npz

            write_npz(path, arrays, runner_dataset.metadata.to_json())
        else:
            _folder_with(runner_dataset, path, observations=obs)
        with pytest.raises(UserError) as err:
            OfflineDataset.load(path)
        messages.append(str(err.value).split(": ", 1)[1])
    assert messages[0] == messages[1] and "row" in messages[0]
    wide = _folder_with(runner_dataset, tmp_path / "f64", actions=runner_dataset.actions.astype(
        np.float64))
    with pytest.raises(UserError, match="must be float32 in a memory-mapped dataset"):
        OfflineDataset.load(wide)
    (wide / "metadata.json").unlink()
    with pytest.raises(UserError, match="missing metadata.json"):
        OfflineDataset.load(wide)


def test_rows_read_like_the_whole_array_with_the_absorbing_state() -> None:
    """Rows gathers and chunks exactly what the trainer used to build whole: normalised
    features, a feature subset, the 0 flag, the absorbing row and terminal redirects."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(37, 4)).astype(np.float32)
    mean, std = x.mean(axis=0), x.std(axis=0)
    terminals = np.zeros(37, bool)
    terminals[[5, 36]] = True
    rows = Rows(x, mean, std).select(np.array([3, 1])).with_absorbing(terminals)
    whole = torch.from_numpy(((x - mean) / std).astype(np.float32)[:, [3, 1]])
    expected = torch.cat([torch.cat([whole, torch.zeros(37, 1)], 1), torch.tensor([[0, 0, 1.0]])])
    expected[:37][torch.from_numpy(terminals)] = torch.tensor([0, 0, 1.0])
    assert len(rows) == 38 and rows.width == 3
    assert torch.equal(torch.cat(list(rows.chunks(5))), expected)
    idx = torch.tensor([[37, 0, 5], [36, 12, 37]])
    assert torch.equal(rows.gather(idx), expected[idx])
    # in memory, normalised once: the same numbers bit for bit
    once = scaled(x, mean, std).select(np.array([3, 1])).with_absorbing(terminals)
    assert once.shift is None and torch.equal(torch.cat(list(once.chunks(5))), expected)


SMALL: dict[str, Any] = {
    "algorithm": "doi",
    "skills": 2,
    "epsilon": 0.5,
    "seed": 3,
    "character": None,
    "expert_features": ["vx", "goal_dx"],
    "diversity_features": ["y"],
    "hidden": [16],
    "batch_size": 128,
    "chunk_size": 500,  # several chunks per full-dataset pass
    "discriminator_steps": 20,
    "expert_value_steps": 20,
    "skill_init_steps": 10,
    "outer_iterations": 2,
    "value_steps": 10,
    "skill_steps": 10,
    "policy_steps": 20,
    "disdain_heads": 2,
    "disdain_beta": 0.1,
}


def test_the_folder_trains_to_the_same_summary_as_the_npz(
    runner_dataset: OfflineDataset, tmp_path: Path
) -> None:
    from npcskills.data.collect import dataset_to_traces
    from npcskills.train.lifecycle import train

    runner_dataset.save(tmp_path / "d.npz")
    runner_dataset.save(tmp_path / "d")
    dataset_to_traces(runner_dataset).save(tmp_path / "traces.npz")
    summaries = []
    for name in ("d.npz", "d"):
        config = tmp_path / f"{name}.yaml"
        data = {"dataset": name, "traces": "traces.npz"}
        config.write_text(yaml.safe_dump(SMALL | {"data": data}))
        summaries.append(train(config, out=tmp_path / f"run-{name}", quiet=True).summary)
    npz, folder = summaries
    assert folder["data"]["dataset"].endswith("/d") and npz["data"]["dataset"].endswith("d.npz")
    assert folder["data"]["dataset_sha256"] != npz["data"]["dataset_sha256"]
    for s in summaries:
        for key in ("run_id", "wall_seconds"):
            s.pop(key)
        s["data"].pop("dataset")
        s["data"].pop("dataset_sha256")
    assert json.dumps(folder, sort_keys=True) == json.dumps(npz, sort_keys=True)


# -- issue 27: the folder replaced only when npcskills wrote it; cut arrays named -------------
def test_collect_never_replaces_the_current_folder(
    run_cli: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`collect -o .` was a traceback after the whole collection (and left a temporary folder
    behind); it is refused before any work, and the folder is as it was."""
    (tmp_path / "mine.txt").write_text("mine")
    monkeypatch.chdir(tmp_path)
    for out in (".", str(tmp_path), ".."):
        code, _, err = run_cli("collect", "runner", "-o", out, "--episodes", "2", "--quiet")
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert "is the current folder (or holds it)" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.txt"]


def test_collect_replaces_an_earlier_collection_and_an_empty_folder(
    run_cli: Any, tmp_path: Path
) -> None:
    (tmp_path / "empty").mkdir()
    for out in (tmp_path / "data", tmp_path / "data", tmp_path / "empty"):
        code, _, err = run_cli("collect", "runner", "-o", str(out), "--episodes", "2", "--quiet")
        assert code == 0, err
        assert OfflineDataset.load(out).size == 400
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "empty"]  # no .old left


def test_an_array_cut_short_while_mapped_is_one_line_not_a_silent_kill(
    runner_dataset: OfflineDataset, tmp_path: Path
) -> None:
    """A memory-mapped file truncated by another process while it is read: the kernel sends
    SIGBUS, which killed the trainer without a word (exit -7); now one line and exit 2."""
    import subprocess
    import sys

    folder = tmp_path / "data"
    runner_dataset.save(folder)
    script = (
        "import os, numpy as np\n"
        "from npcskills.data.dataset import OfflineDataset\n"
        f"data = OfflineDataset.load({str(folder)!r})\n"
        f"os.truncate({str(folder / 'observations.npy')!r}, 128)  # inside the header\n"
        "print(float(np.asarray(data.observations[-1]).sum()))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert len(lines) == 1 and lines[0].startswith(f"error: {folder}:"), lines
    assert "cut short or removed while in use (SIGBUS)" in lines[0]
