"""The bad, extreme and hostile inputs of issues 9 and 27, as one table the fuzz test walks.

Each :class:`Case` is a command line (``{dir}`` is the folder :func:`make_inputs` filled),
the exit status it must give and words its first line must hold. A new command is held to
the same bar by adding its rows here. Kept apart from the test module so that a script can
run the same table against another checkout (the "before" column of the issue's table).
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from npcskills.config.loading import parse_overrides
from npcskills.data.collect import collect, dataset_to_traces
from npcskills.data.dataset import OfflineDataset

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
    timeout: int | None = None  # a subprocess with this limit (the old code hung on it)


def _train(*sets: str) -> tuple[str, ...]:
    return ("train", "{dir}/cfg.yaml", "--out", "{dir}/run", "--quiet",
            *(a for s in sets for a in ("--set", s)))


def _validate(*args: str) -> tuple[str, ...]:
    return ("validate", "{dir}/cfg.yaml", *args)


LONG_NAME = "n" * 300
LONG_PATH = "/".join(["d" * 200] * 23)  # 4.6 kB
DEEP = "[" * 5000 + "]" * 5000  # JSON and YAML nested 5000 levels (Python's parsers recurse)
BIG_INT = "1" * 5000  # an integer of 5000 digits (Python refuses str -> int past 4300)


def _record(log: str) -> tuple[str, ...]:
    return ("record", "runner", "-o", "{dir}/replayed.csv", "--inputs", f"{{dir}}/{log}")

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
    # -- issue 27: JSON and YAML bounded in depth and integer length (were tracebacks) -------
    Case("config nested 5000 deep", ("train", "{dir}/deep.yaml"), 2,
         ("deep.yaml", "nested deeper than 64")),
    Case("config with a 5000-digit integer", ("train", "{dir}/bigint.yaml"), 2,
         ("bigint.yaml", "integer of 5000")),
    Case("--set value nested 5000 deep", _train(f"hidden={DEEP}"), 2,
         ("--set hidden", "nested deeper than 64")),
    Case("npz metadata nested 5000 deep", _train("data.dataset={dir}/deep_meta.npz"), 2,
         ("deep_meta.npz", "'metadata'", "nested deeper than 64")),
    Case("npz metadata with a 5000-digit integer", _train("data.dataset={dir}/bigint_meta.npz"),
         2, ("bigint_meta.npz", "integer of 5000 digits")),
    Case("dataset folder metadata.json nested 5000 deep",
         _train("data.dataset={dir}/deep_folder"), 2, ("metadata.json", "nested deeper")),
    Case("input log nested 5000 deep", _record("deep.inputs.json"), 2,
         ("deep.inputs.json", "nested deeper than 64")),
    Case("input log with a 5000-digit seed", _record("bigint.inputs.json"), 2,
         ("bigint.inputs.json", "integer of 5000 digits")),
    # -- issue 27: what a path is, named (a FIFO was "no such file", or hung a read) ---------
    Case("config is a named pipe", ("train", "{dir}/fifo.yaml"), 2,
         ("fifo.yaml", "named pipe (FIFO)")),
    Case("config is a symbolic link loop", ("train", "{dir}/loop.yaml"), 2,
         ("loop.yaml", "symbolic link that loops")),
    Case("config is a device", ("train", "/dev/null"), 2, ("/dev/null", "character device")),
    Case("traces are a named pipe", _validate("--traces", "{dir}/fifo.csv"), 2,
         ("fifo.csv", "named pipe (FIFO)")),
    Case("input log is a named pipe", _record("fifo.inputs.json"), 2,
         ("fifo.inputs.json", "named pipe (FIFO)")),
    Case("dataset folder array is a link out of it", _train("data.dataset={dir}/link_folder"),
         2, ("observations.npy", "symbolic link")),
    # -- issue 27: memory-mapped arrays read as what they are -------------------------------
    Case("dataset folder array truncated", _train("data.dataset={dir}/cut_folder"), 2,
         ("observations.npy", "truncated", "its header says")),
    Case("dataset folder array with a 20 kB header", _train("data.dataset={dir}/header_folder"),
         2, ("observations.npy", "header is longer than 10000 bytes")),
    # -- issue 27: bounds ------------------------------------------------------------------
    Case("control_dt 1e-320", _train("data.dataset={dir}/dt_tiny.npz", *TINY), 2,
         ("dt_tiny.npz", "control_dt", "[0.0001, 3600]", "1e-320")),
    Case("action bound 1e39", _train("data.dataset={dir}/bound_huge.npz", *TINY), 2,
         ("bound_huge.npz", "action_low", "at most 1e+09")),
    Case("episode ids 2^63-1 and 2^63-2 in a CSV (merged)", _validate("--traces",
                                                                       "{dir}/id_big.csv"),
         2, ("id_big.csv", "episode id", "2^53")),
    Case("episode ids 1e30 in a dataset", _train("data.dataset={dir}/id_huge.npz"), 2,
         ("id_huge.npz", "episode_ids", "2^53")),
    Case("eval --episodes 1000000000", ("eval", "{dir}/adir", "--episodes", "1000000000"), 2,
         ("--episodes", "1000000000", "2<=x<=1000")),
    Case("demo --episodes 1000000000", ("demo", "{dir}/adir", "--episodes", "1000000000"), 2,
         ("--episodes", "1000000000", "1<=x<=1000")),
    # -- issue 27: the duplicate-name check is linear (20k names took 8.8 s, 100k ~220 s) ----
    Case("a CSV of 100,006 columns", _validate("--traces", "{dir}/wide.csv"), 1,
         ("warning", "wide.csv", "f19 and 99980 more"), timeout=120),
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


def _npz_with_metadata_text(path: Path, base: Path, text: str) -> None:
    with np.load(base, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files if k != "metadata"}
    np.savez(path, **arrays, metadata=np.array(text))


def _npz_with_arrays(path: Path, base: Path, **changes: np.ndarray) -> None:
    with np.load(base, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    np.savez(path, **{**arrays, **changes})


def _npy_with_header(path: Path, array: np.ndarray, pad: int) -> None:
    """``array`` as a version 2.0 ``.npy`` whose header is padded by ``pad`` spaces."""
    header = (f"{{'descr': '{array.dtype.str}', 'fortran_order': False, 'shape': "
              f"{array.shape}, }}" + " " * pad + "\n").encode("latin1")
    path.write_bytes(b"\x93NUMPY\x02\x00" + struct.pack("<I", len(header)) + header
                     + np.ascontiguousarray(array).tobytes())


def _issue_27_inputs(folder: Path) -> None:
    """The files of issue 27's rows: deep and huge JSON and YAML, pipes, links, cut arrays."""
    d = folder / "d.npz"
    (folder / "deep.yaml").write_text(f"hidden: {DEEP}\n")
    (folder / "bigint.yaml").write_text(f"seed: {BIG_INT}\n")
    _npz_with_metadata_text(folder / "deep_meta.npz", d, DEEP)
    meta = json.loads(str(np.load(d, allow_pickle=False)["metadata"]))
    text = json.dumps(meta)
    _npz_with_metadata_text(folder / "bigint_meta.npz", d,
                            text.replace(f'"seed": {meta["seed"]}', f'"seed": {BIG_INT}'))
    _write_dataset(folder / "dt_tiny.npz", d, control_dt=1e-320)
    _write_dataset(folder / "bound_huge.npz", d, action_low=[-1e39, -1e39])
    ids = np.load(d, allow_pickle=False)["episode_ids"].astype(np.float64)
    _npz_with_arrays(folder / "id_huge.npz", d, episode_ids=ids * 1e30)
    dataset = OfflineDataset.load(d)
    for name in ("deep_folder", "cut_folder", "header_folder", "link_folder"):
        dataset.save(folder / name)
    (folder / "deep_folder" / "metadata.json").write_text(DEEP)
    obs = folder / "cut_folder" / "observations.npy"
    obs.write_bytes(obs.read_bytes()[: obs.stat().st_size // 2])
    _npy_with_header(folder / "header_folder" / "observations.npy",
                     np.asarray(dataset.observations), 20_000)
    outside = folder / "observations_elsewhere.npy"
    os.replace(folder / "link_folder" / "observations.npy", outside)
    os.symlink(outside, folder / "link_folder" / "observations.npy")
    os.mkfifo(folder / "fifo.yaml")
    os.mkfifo(folder / "fifo.csv")
    os.mkfifo(folder / "fifo.inputs.json")
    os.symlink(folder / "loop.yaml", folder / "loop.yaml")
    head = ('{"format": "npcskills.inputs", "version": 1, "character": "runner", "seed": %s, '
            '"control_dt": 0.05, "axes": ["right", "up"], "episodes": %s}')
    (folder / "deep.inputs.json").write_text(head % ("0", DEEP))
    (folder / "bigint.inputs.json").write_text(head % (BIG_INT, "[]"))
    traces = np.load(folder / "t.npz", allow_pickle=False)["observations"][:4]
    rows = [[2**63 - 1, *traces[0]], [2**63 - 1, *traces[1]], [2**63 - 2, *traces[2]],
            [2**63 - 2, *traces[3]]]
    names = ["x", "y", "vx", "vy", "goal_dx", "goal_dy"]
    (folder / "id_big.csv").write_text("episode," + ",".join(names) + "\n" + "".join(
        f"{r[0]}," + ",".join(f"{v:.9g}" for v in r[1:]) + "\n" for r in rows))
    wide = names + [f"f{i}" for i in range(100_000)]
    line = ",".join(["0.5"] * len(wide)) + "\n"
    (folder / "wide.csv").write_text(",".join(wide) + "\n" + line * 3)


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
    _issue_27_inputs(folder)


def _merged(base: dict, extra: dict) -> dict:
    out = dict(base)
    for key, value in extra.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and key in out else value
    return out
