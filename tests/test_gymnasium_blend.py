"""benchmarks/gymnasium_blend.py on tiny sizes: the blends it clones are what it says.

Each share's dataset holds the expert's noisy episodes and slower variants of its gait in
that share of the rows, and every (share, seed) pair gives one cloned, exported and driven
policy; bad arguments are refused before any work.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from benchmark_import import benchmarks_importable

from npcskills.data.dataset import OfflineDataset

with benchmarks_importable():
    import gymnasium_blend as blend


def test_each_share_is_cloned_from_a_blend_of_that_share(tmp_path: Path) -> None:
    result = blend.run(blend.parse(["--quick", "--out", str(tmp_path), "--shares", "0", "0.5",
                                    "--seeds", "2"]))
    rows = result["clones"]
    assert [(r["slower_share_of_rows"], r["train_seed"]) for r in rows] == [
        (0.0, 0), (0.0, 1), (0.5, 0), (0.5, 1)]
    for share, folder in ((0.0, "share-0"), (0.5, "share-0.5")):
        data = OfflineDataset.load(tmp_path / folder / "offline.npz")
        kinds = np.asarray(data.metadata.extra["episode_behaviours"])[data.episode_ids]
        assert (kinds == "expert_slower").mean() == share
        config = yaml.safe_load((tmp_path / folder / "run-seed1" / "config.yaml").read_text())
        assert config["algorithm"] == "bc" and config["seed"] == 1 and config["skills"] == 1
        assert (tmp_path / folder / "run-seed1" / "onnx" / "manifest.json").is_file()
    for r in rows:
        assert len(r["per_episode"]) == 2
        assert r["forward_speed"] == pytest.approx(float(np.median(r["per_episode"])), abs=1e-3)


@pytest.mark.parametrize("argv", [["--shares", "0.95"], ["--shares", "-0.1"], ["--seeds", "0"]])
def test_bad_arguments_are_refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        blend.parse(argv)
    assert exc.value.code == 2 and argv[0] in capsys.readouterr().err
