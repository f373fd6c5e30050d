"""The bad, extreme and hostile inputs of issue 9, as one table the fuzz test walks.

Each :class:`Case` is a command line (``{dir}`` is the folder :func:`make_inputs` filled),
the exit status it must give and words its first line must hold. A new command is held to
the same bar by adding its rows here. Kept apart from the test module so that a script can
run the same table against another checkout (the "before" column of the issue's table).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from npcskills.config.loading import parse_overrides
from npcskills.data.collect import collect, dataset_to_traces

TINY = [
    "skills=2",
    "networks.hidden=[16]",
    "networks.policy_hidden=[16]",
    "optimiser.batch_size=128",
    "ratios.discriminator_steps=20",
    "ratios.expert_value_steps=20",
    "loop.skill_init_steps=5",
    "loop.outer_iterations=2",
    "loop.value_steps=5",
    "loop.skill_steps=5",
    "extraction.steps=10",
]
"""A training of seconds on the files below (what the accepted cases train with)."""


@dataclass(frozen=True)
class Case:
    name: str
    args: tuple[str, ...]
    code: int
    words: tuple[str, ...]  # each in the first line (stderr's for errors, else stdout's)
    slow: bool = False  # needs a subprocess (a crash in the old code would take pytest down)


def _train(*sets: str) -> tuple[str, ...]:
    return ("train", "{dir}/cfg.yaml", "--out", "{dir}/run", "--quiet",
            *(a for s in sets for a in ("--set", s)))


def _validate(*args: str) -> tuple[str, ...]:
    return ("validate", "{dir}/cfg.yaml", *args)


LONG_NAME = "n" * 300
LONG_PATH = "/".join(["d" * 200] * 23)  # 4.6 kB

CASES: tuple[Case, ...] = (
    # -- config bounds: refused when the config is read, before any work ---------------------
    Case("seed overflow", _train("seed=99999999999999999999"), 2, ("'seed'", "4294967295")),
    Case("epsilon inf", _train("epsilon=.inf"), 2, ("'epsilon'", "inf")),
    Case("epsilon nan", _train("epsilon=.nan"), 2, ("'epsilon'", "nan")),
    Case("hidden huge", _train("networks.hidden=[200000,200000]"), 2,
         ("'networks.hidden'", "4096")),
    Case("hidden too deep", _train("networks.hidden=[8,8,8,8,8,8,8,8,8]"), 2,
         ("'networks.hidden'", "layers")),
    Case("threads huge", _train("optimiser.threads=100000"), 2,
         ("'optimiser.threads'", "256"), slow=True),
    Case("batch huge", _train("optimiser.batch_size=1000000000"), 2,
         ("'optimiser.batch_size'", "131072")),
    Case("skills 1000", _train("skills=1000"), 2, ("'skills'", "64")),
    Case("mu_init nan", _train("loop.mu_init=.nan"), 2, ("'loop.mu_init'", "nan")),
    Case("mu_init inf", _train("loop.mu_init=.inf"), 2, ("'loop.mu_init'", "inf")),
    Case("lr nan", _train("optimiser.lr=.nan"), 2, ("'optimiser.lr'", "nan")),
    Case("lr inf", _train("optimiser.lr=.inf"), 2, ("'optimiser.lr'", "inf")),
    Case("steps huge", _train("extraction.steps=1000000000"), 2, ("'extraction.steps'",)),
    Case("bool as int", _train("skills=true"), 2, ("'skills'", "must be int", "True")),
    Case("bool as float", _train("epsilon=yes"), 2, ("'epsilon'", "must be float", "True")),
    Case("diversity []", _train("features.diversity=[]"), 2,
         ("'features.diversity'", "empty", "null")),
    Case("expert []", _train("features.expert=[]"), 2, ("'features.expert'", "empty")),
    Case("300-char name", _train(f"data.traces={LONG_NAME}.npz"), 2,
         ("'data.traces'", "255")),
    Case("4.5 kB path", _train(f"data.dataset=/{LONG_PATH}.npz"), 2,
         ("'data.dataset'", "4096")),
    Case("folder as dataset", _train("data.dataset={dir}/adir"), 2,
         ("adir", "is a folder without metadata.json", "a .npz file or a dataset folder")),
    Case("folder as config", ("train", "{dir}/adir"), 2, ("adir", "is a folder")),
    Case("cache_dir a file", _train("character=runner", "data.dataset=null",
                                    "data.cache_dir={dir}/afile"), 2,
         ("'data.cache_dir'", "afile", "is a file")),
    Case("text named .npz", _train("data.dataset={dir}/text.npz"), 2,
         ("text.npz", "not an .npz", "zip")),
    Case("batch above data", _validate("--set", "optimiser.batch_size=100000"), 1,
         ("warning", "batch_size 100000", "whole")),
    # -- dataset metadata ----------------------------------------------------------------------
    Case("control_dt true", _train("data.dataset={dir}/dt_true.npz"), 2,
         ("dt_true.npz", "control_dt", "True")),
    Case("control_dt Infinity", _train("data.dataset={dir}/dt_inf.npz"), 2,
         ("dt_inf.npz", "control_dt", "inf")),
    Case("control_dt negative", _train("data.dataset={dir}/dt_neg.npz"), 2,
         ("dt_neg.npz", "control_dt", "-0.05")),
    Case("action low > high", _train("data.dataset={dir}/lowhigh.npz"), 2,
         ("lowhigh.npz", "action_low", "below")),
    Case("action bound bool", _train("data.dataset={dir}/lowbool.npz"), 2,
         ("lowbool.npz", "action_low")),
    Case("traces control_dt negative", _train("data.traces={dir}/tdt_neg.npz"), 2,
         ("tdt_neg.npz", "control_dt")),
    # -- bringing one's own traces ------------------------------------------------------------
    Case("csv with BOM", _validate("--traces", "{dir}/bom.csv"), 0, ("validate", "ok")),
    Case("csv blank lines", _validate("--traces", "{dir}/blank.csv"), 0, ("validate", "ok")),
    Case("csv Episode header", _validate("--traces", "{dir}/upper.csv"), 0, ("validate", "ok")),
    Case("csv without header", _validate("--traces", "{dir}/noheader.csv"), 2,
         ("noheader.csv", "header")),
    Case("csv ; separated", _validate("--traces", "{dir}/semi.csv"), 2,
         ("semi.csv", "';'", "comma")),
    Case("csv unknown column", _validate("--traces", "{dir}/extra.csv"), 1,
         ("warning", "extra.csv", "health")),
    Case("csv t column", _validate("--traces", "{dir}/t_ok.csv"), 0, ("validate", "ok")),
    Case("csv t at another rate", _validate("--traces", "{dir}/t_60hz.csv"), 2,
         ("t_60hz.csv", "60 Hz", "20 Hz")),
    Case("csv t going back", _validate("--traces", "{dir}/t_back.csv"), 2,
         ("t_back.csv", "'t'", "increase")),
    Case("train csv unknown column", _train("data.traces={dir}/extra.csv", *TINY), 0,
         ("run directory",)),
    Case("train from files", _train(*TINY), 0, ("run directory",)),
    # -- npcskills validate ---------------------------------------------------------------------
    Case("validate clean", _validate(), 0, ("validate", "ok")),
    Case("validate json", _validate("--json"), 0, ('"status": "ok"',)),
    Case("validate files only", ("validate", "--dataset", "{dir}/d.npz", "--traces",
                                 "{dir}/t.npz", *(a for s in TINY for a in ("--set", s))),
         0, ("validate", "ok")),
    # the default lr needs over 1000 discriminator steps even for traces 70 std away
    Case("validate uncovered", _validate("--traces", "{dir}/far.csv", "--set", "optimiser.lr=0.01",
                                         "--set", "ratios.discriminator_steps=200"), 1,
         ("warning", "not covered")),
    Case("validate mismatch", _validate("--traces", "{dir}/walker.csv"), 2,
         ("walker.csv", "torso_height")),
    Case("validate no config", ("validate",), 2, ("CONFIG", "--dataset")),
    Case("validate missing", _validate("--dataset", "{dir}/nothing.npz"), 2,
         ("nothing.npz", "no such file")),
)


def _write_dataset(path: Path, base: Path, **meta_changes: object) -> None:
    with np.load(base, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(str(arrays.pop("metadata")))
    meta.update(meta_changes)
    text = json.dumps(meta)  # json writes Infinity for inf, as a hand-edited file might
    np.savez(path, **arrays, metadata=np.array(text))


def _csv(path: Path, header: list[str], rows: np.ndarray, sep: str = ",", bom: bool = False,
         blank: bool = False, with_header: bool = True) -> None:
    lines = [sep.join(header)] if with_header else []
    for i, row in enumerate(rows.tolist()):
        lines.append(sep.join(f"{v:.9g}" for v in row))
        if blank and i % 7 == 0:
            lines.append("")
    path.write_text(("\ufeff" if bom else "") + "\n".join(lines) + "\n", encoding="utf-8")


def make_inputs(folder: Path) -> None:
    """Tiny runner data and every bad file the table names, in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    dataset, _ = collect("runner", "mixed", episodes=8, seed=3, progress=False)
    dataset.save(folder / "d.npz")
    expert, _ = collect("runner", "expert", episodes=2, seed=4, progress=False)
    traces = dataset_to_traces(expert)
    traces.save(folder / "t.npz")
    (folder / "cfg.yaml").write_text(yaml.safe_dump(_merged(
        {"character": None, "data": {"dataset": "d.npz", "traces": "t.npz"},
         "features": {"expert": ["vx", "goal_dx"], "diversity": ["y"]}},
        parse_overrides(TINY))))
    (folder / "adir").mkdir(exist_ok=True)
    (folder / "afile").write_text("a file, not a folder\n")
    (folder / "text.npz").write_text("observations,actions\n1,2\n")
    d = folder / "d.npz"
    _write_dataset(folder / "game.npz", d, env=None)  # a game's own log: no character
    _write_dataset(folder / "dt_true.npz", d, control_dt=True)
    _write_dataset(folder / "dt_inf.npz", d, control_dt=float("inf"))
    _write_dataset(folder / "dt_neg.npz", d, control_dt=-0.05)
    _write_dataset(folder / "lowhigh.npz", d, action_low=[1.0, 1.0], action_high=[-1.0, -1.0])
    _write_dataset(folder / "lowbool.npz", d, action_low=[True, -1.0])
    meta = dict(traces.metadata, control_dt=-0.05)
    np.savez(folder / "tdt_neg.npz", observations=traces.observations,
             episode_ids=traces.episode_ids, metadata=np.array(json.dumps(meta)))
    names = list(traces.feature_names)
    table = np.column_stack([traces.episode_ids, traces.observations])
    header = ["episode", *names]
    _csv(folder / "bom.csv", header, table, bom=True)
    _csv(folder / "blank.csv", header, table, blank=True)
    _csv(folder / "upper.csv", ["Episode", *[n.upper() for n in names]], table)
    _csv(folder / "noheader.csv", header, table, with_header=False)
    _csv(folder / "semi.csv", header, table, sep=";")
    health = np.column_stack([table, np.ones(len(table))])
    _csv(folder / "extra.csv", [*header, "health"], health)
    t = np.zeros(len(table))
    for ep in np.unique(traces.episode_ids):
        rows = np.flatnonzero(traces.episode_ids == ep)
        t[rows] = np.arange(len(rows)) * 0.05
    _csv(folder / "t_ok.csv", [*header, "t"], np.column_stack([table, t]))
    _csv(folder / "t_60hz.csv", [*header, "t"], np.column_stack([table, t / 3]))
    t_back = t.copy()
    t_back[5] = t_back[3]
    _csv(folder / "t_back.csv", [*header, "t"], np.column_stack([table, t_back]))
    far = table.copy()
    far[:, 1 + names.index("vx")] += 50.0  # far outside anything the offline data visits
    _csv(folder / "far.csv", header, far)
    _csv(folder / "walker.csv", ["episode", "torso_height"], table[:, :2])


def _merged(base: dict, extra: dict) -> dict:
    out = dict(base)
    for key, value in extra.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and key in out else value
    return out
