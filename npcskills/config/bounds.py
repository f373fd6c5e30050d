"""The values every config key accepts, why, and which keys make others meaningless.

:data:`BOUNDS` is the one table: :func:`validate` enforces its numbers, ``npcskills init``
comments every key with its words, and docs/config.md is generated from it with the schema
(:mod:`npcskills.config.reference`; a test compares them). :func:`validate` also refuses
combinations that cannot mean what they say; :func:`unused_keys` names keys a config states
that another key makes meaningless (train and validate print them as warnings). This module
does not import torch.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from npcskills import characters
from npcskills.algorithms import ALGORITHMS
from npcskills.config.schema import ABSORBING_VALUES, FOCUS, LEAVE_OUT, WEIGHTS, TrainConfig
from npcskills.data.minarifolder import minari_data_dir
from npcskills.data.npyfolder import METADATA
from npcskills.data.npz import check_is_zip
from npcskills.errors import UserError
from npcskills.fileio import not_a_file
from npcskills.stacking import HISTORY_MAX

SEED_MAX = 2**32 - 1
PATH_MAX_BYTES = 4096  # Linux PATH_MAX
NAME_MAX_BYTES = 255  # one file or folder name (NAME_MAX on Linux, macOS and Windows)


@dataclass(frozen=True)
class Bound:
    """The values one config key accepts, in words, and why; the one table of them.

    Numeric bounds (``low``/``high``) are enforced by :func:`validate` from this record, for
    a list key on every item (with at most ``max_items`` items); keys without numbers
    (choices, names, paths) are checked by the code in :func:`validate` and
    :func:`check_data_paths` that ``words`` describes.
    """

    why: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    null: bool = False
    max_items: int | None = None
    text: str | None = None  # the words of a bound that has no numbers
    choices: tuple[str, ...] | None = None  # a choice key's values, checked by validate

    @property
    def numeric(self) -> bool:
        return self.low is not None or self.high is not None

    @property
    def words(self) -> str:
        if self.text is not None:
            return self.text
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        low, high = _number(self.low), _number(self.high)
        if self.high is None:
            core = f"{'>' if self.low_open else '>='} {low}"
        else:
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            core = f"in {left}{low}, {high}{right}"
        if self.max_items is not None:
            core = f"at most {self.max_items} sizes, each {core}"
        return core + (", or null" if self.null else "")

    def accepts(self, value: Any) -> bool:
        """Whether ``value`` (already type-checked) is inside the bound; NaN never is."""
        if value is None:
            return self.null
        if self.choices is not None:
            return value in self.choices
        if isinstance(value, list):
            if self.max_items is not None and len(value) > self.max_items:
                return False
            return all(self._in_range(v) for v in value)
        return self._in_range(value)

    def _in_range(self, v: float) -> bool:
        above = self.low is None or (v > self.low if self.low_open else v >= self.low)
        below = self.high is None or (v < self.high if self.high_open else v <= self.high)
        return bool(above and below)


def _number(x: float | None) -> str:
    return str(int(x)) if x is not None and float(x).is_integer() else str(x)


_STEPS_WHY = "gradient steps; ten million is days on a CPU, so more is a typo"
_SEED_WHY = "numpy's and torch's generators take 32-bit seeds; a larger one overflowed torch"
_LAYERS_WHY = (
    "a 4096 x 4096 layer is 16.8 M weights per skill, and [200000, 200000] asked for 160 GB; "
    "8 layers is a typo guard (the demos use 2)"
)
_PATH_WHY = (
    f"a name over {NAME_MAX_BYTES} bytes or a path over {PATH_MAX_BYTES} bytes cannot be "
    "opened: 'File name too long'"
)
_GAIN_WHY = "gains on an error scaled by epsilon"

BOUNDS: dict[str, Bound] = {
    "algorithm": Bound("the trainer knows these (npcskills/algorithms.py)",
                       text=f"one of {', '.join(ALGORITHMS)}"),
    "skills": Bound(
        "every skill is a member of each batched network and a class of the skill "
        "discriminator; 1000 ran on for minutes in issue 9",
        1, 64,
    ),
    "epsilon": Bound(
        "a KL budget in nats: the runner demo's offline data measure 0.35 from the expert, "
        "100 constrains nothing, and inf made the loop's loss NaN", 0, 100,
    ),
    "seed": Bound(_SEED_WHY, 0, SEED_MAX),
    "character": Bound(
        "the built-in characters; null reads a game's own files",
        text=f"one of {', '.join(characters.names())}, or null",
    ),
    "data.dataset": Bound(
        _PATH_WHY,
        text="an existing .npz file or dataset folder (relative to this file's folder), or null",
    ),
    "data.traces": Bound(
        _PATH_WHY,
        text="an existing .npz or .csv file (relative to this file's folder), or null",
    ),
    "data.behaviour": Bound(
        "the collector runs these", text="mixed, expert, a style or random (see `npcskills envs`)"
    ),
    "data.episodes": Bound("collection time grows with it; 100000 is hours", 1, 100_000),
    "data.expert_episodes": Bound("collection time grows with it", 1, 100_000),
    "data.seed": Bound(_SEED_WHY, 0, SEED_MAX),
    "data.expert_seed": Bound(_SEED_WHY, 0, SEED_MAX),
    "data.cache_dir": Bound(_PATH_WHY, text="a folder (not a file), or null"),
    "features.expert": Bound(
        "the imitation constraint must see at least one feature; [] used to mean all of them",
        text="a non-empty list of the traces' feature names, or null (all of them)",
    ),
    "features.diversity": Bound(
        "the skill discriminator must see at least one feature; [] used to mean all of them",
        text="a non-empty list of observation feature names, or null (all of them)",
    ),
    "features.policy": Bound(
        "what each policy reads, in the asset's input order; [] would be no input at all",
        text="a non-empty list of observation feature names, each once, or null (all of them)",
    ),
    "features.history": Bound(
        "frames per policy input (ML-Agents' Stacked Vectors); the input grows k-fold, and "
        "16 frames at 50 Hz is a third of a second",
        1, HISTORY_MAX,
    ),
    "networks.hidden": Bound(_LAYERS_WHY, 1, 4096, max_items=8),
    "networks.policy_hidden": Bound(_LAYERS_WHY, 1, 4096, max_items=8, null=True),
    "ratios.discriminator_steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "ratios.gradient_penalty": Bound("a weight beside a loss of order 1", 0, 10_000),
    "ratios.expert_value_steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "ratios.gamma": Bound(
        "1 drops the (1 - gamma) V(s0) term of the dual and the values diverge", 0, 1,
        low_open=True, high_open=True,
    ),
    "ratios.log_ratio_clip": Bound(
        "exp(50) is 5e21, inside float32; more is no clip at all", 0, 50,
        low_open=True, null=True,
    ),
    "loop.skill_init_steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "loop.outer_iterations": Bound("each iteration is hundreds of steps and a checkpoint",
                                   0, 10_000),
    "loop.settle_iterations": Bound(
        "iterations in a row that must be settled before the loop stops; 100 is past any "
        "outer_iterations a CPU finishes in a day", 0, 100,
    ),
    "loop.value_steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "loop.skill_steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "loop.discriminator_heads": Bound("an ensemble of skill discriminators", 1, 64),
    "loop.lr_mu": Bound(
        "a multiplier step: the trainer clips |mu_z| at 5, so a huge one only makes mu bang "
        "between the bounds (a test does that at 1e6)", 0, 1_000_000, low_open=True,
    ),
    "loop.mu_init": Bound(
        "the trainer keeps |mu_z| <= 5, sigma(mu) in [0.0067, 0.9933]; NaN and inf were "
        "accepted", -5, 5,
    ),
    "extraction.steps": Bound(_STEPS_WHY, 0, 10_000_000),
    "extraction.patience": Bound(
        "checks in a row without a fall of the held-out loss; at the default check_every "
        "1000 checks is 250,000 steps", 0, 1000,
    ),
    "extraction.check_every": Bound(
        "steps between checks; each check is a pass over up to 16,384 held-out rows",
        1, 1_000_000,
    ),
    "extraction.weights": Bound("the two weightings behaviour cloning knows", choices=WEIGHTS),
    "extraction.focus": Bound("the selections behaviour cloning knows", choices=FOCUS),
    "extraction.leave_out": Bound(
        "train.log says how many rows it takes out", choices=LEAVE_OUT,
    ),
    "optimiser.batch_size": Bound(
        "rows per step; 2^17 rows of 256 units is 134 MB per layer and skill, and 10^9 was "
        "killed at 24 GB in issue 9. A batch at or above the data's rows means the whole data each "
        "value and policy step (exact; train and validate say so once)", 1, 2**17,
    ),
    "optimiser.lr": Bound("Adam moves each weight by about lr a step, so above 1 it is no small "
                          "step; inf was accepted", 0, 1, low_open=True),
    "optimiser.threads": Bound(
        "torch's intra-op pool: 100000 crashed the process with a segmentation fault in "
        "issue 9, and more threads than cores only slow a run", 1, 256,
    ),
    "optimiser.chunk_size": Bound(
        "rows per full-dataset pass; 2^20 rows of 4096 units is 17 GB", 1, 2**20,
    ),
    "experimental.imitation_weight": Bound("a weight sigma(mu) in (0, 1]", 0, 1, low_open=True,
                                           null=True),
    "experimental.mu_kp": Bound(_GAIN_WHY, 0, 100),
    "experimental.mu_kd": Bound(_GAIN_WHY, 0, 100),
    "experimental.disdain_beta": Bound("a weight beside a reward of order 1", 0, 100),
    "experimental.absorbing_value": Bound("the two ways V(s_abs) is had",
                                          choices=ABSORBING_VALUES),
    "experimental.policy_selection_episodes": Bound(
        "rollouts: 4 snapshots x skills x this many episodes, each a full episode in the "
        "simulator", 0, 100,
    ),
}
"""Every config key (dotted within its section) -> its bound and why (docs/training.md)."""


# -- checking ----------------------------------------------------------------------------------
def validate(config: TrainConfig) -> None:
    """Bounds, choices and combinations, before any work; each failure one line naming
    the key."""
    for key, bound in BOUNDS.items():
        value = value_at(config, key)
        if (bound.numeric or bound.choices is not None) and not bound.accepts(value):
            raise UserError(f"'{key}' must be {bound.words}, got {value!r}: {bound.why}")
    if config.algorithm not in ALGORITHMS:  # read now: a recipe may add one at run time
        raise UserError(f"'algorithm' must be one of {', '.join(ALGORITHMS)}, got "
                        f"{config.algorithm!r}: {BOUNDS['algorithm'].why}")
    _check_feature_lists(config)
    for key in ("dataset", "traces", "cache_dir"):
        value = getattr(config.data, key)
        problem = None if value is None else path_problem(value)
        if problem is not None:
            raise UserError(f"'data.{key}' {problem}: {BOUNDS['data.' + key].why}")
    known = characters.names()  # read now: a recipe may add one at run time
    if config.character is not None and config.character not in known:
        raise UserError(f"'character' must be one of {', '.join(known)} or null, "
                        f"got {config.character!r}: {BOUNDS['character'].why}")
    if config.character is None and (config.data.dataset is None or config.data.traces is None):
        raise UserError(
            "'character' is null, so 'data.dataset' and 'data.traces' must name files "
            "(there is no character to collect data from)"
        )
    _check_combinations(config)


def _check_feature_lists(config: TrainConfig) -> None:
    for key in ("expert", "diversity", "policy"):
        names = getattr(config.features, key)
        if names is None:
            continue
        where = f"'features.{key}'"
        if not names:
            raise UserError(f"{where} must not be empty: null means every feature, [] would "
                            f"mean none, got {names!r}")
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise UserError(f"{where} names {dupes[0]!r} more than once")
        if not all(names):
            raise UserError(f"{where} must hold non-empty names, got {names!r}")


def _check_combinations(config: TrainConfig) -> None:
    """Keys that cannot mean what they say together: refused, one line each."""
    x = config.experimental
    if x.policy_selection_episodes and config.character is None:
        raise UserError(
            "'experimental.policy_selection_episodes' needs a character (selection rolls the "
            "policies out in its simulator); a run from files keeps the last step's "
            f"policies, so set it to 0, got {x.policy_selection_episodes}"
        )
    if x.imitation_weight is not None and config.algorithm != "doi":
        fixed = ALGORITHMS[config.algorithm].imitation_weight
        raise UserError(
            f"'experimental.imitation_weight' pins doi's weights; {config.algorithm} fixes "
            f"its own at {fixed:g}, so it would be ignored (got {x.imitation_weight!r})"
        )
    if x.disdain_beta > 0 and config.loop.discriminator_heads < 2:
        raise UserError(
            "'experimental.disdain_beta' weighs the disagreement of the skill discriminator's "
            "heads, so it needs 'loop.discriminator_heads' of 2 or more (got "
            f"{config.loop.discriminator_heads})"
        )


def unused_keys(config: TrainConfig, stated: set[str]) -> list[str]:
    """One line for each key the config states that another key makes meaningless."""
    out = []
    if config.algorithm != "doi":
        loop_keys = sorted(k for k in stated if k.startswith("loop.") or k in (
            "experimental.mu_kp", "experimental.mu_kd", "experimental.disdain_beta"))
        if loop_keys:
            out.append(f"algorithm {config.algorithm} has no DOI loop: "
                       f"{', '.join(loop_keys)} {'is' if len(loop_keys) == 1 else 'are'} unused")
    elif config.experimental.imitation_weight is not None:
        pinned = sorted(k for k in stated if k in (
            "loop.lr_mu", "loop.mu_init", "experimental.mu_kp", "experimental.mu_kd"))
        if pinned:
            out.append("experimental.imitation_weight pins the multipliers: "
                       f"{', '.join(pinned)} {'is' if len(pinned) == 1 else 'are'} unused")
    if config.algorithm == "bc" and "ratios.log_ratio_clip" in stated:
        out.append("algorithm bc weighs every row 1: ratios.log_ratio_clip is unused")
    return out


def path_problem(path: str | Path) -> str | None:
    """Why ``path`` can never be opened (a name or the whole too long), or None."""
    text = str(path)
    if len(os.fsencode(text)) > PATH_MAX_BYTES:
        return f"is a path of {len(os.fsencode(text))} bytes, over {PATH_MAX_BYTES}"
    for part in Path(text).parts:
        if len(os.fsencode(part)) > NAME_MAX_BYTES:
            return (
                f"holds a name of {len(os.fsencode(part))} bytes ('{part[:20]}...'), "
                f"over {NAME_MAX_BYTES}"
            )
    return None


def check_data_paths(config: TrainConfig) -> None:
    """The config's data files exist and are files, its cache folder is not a file: checked
    before a run directory is made or data collected (each failure one line)."""
    data = config.data
    for key, kinds in (("dataset", (".npz",)), ("traces", (".npz", ".csv"))):
        value = getattr(data, key)
        if value is None:
            continue
        if key == "dataset" and Path(value).is_dir():
            check_dataset_folder(Path(value))
        else:
            check_input_file(Path(value), f"data.{key}", kinds)
    if data.cache_dir is not None and (data.dataset is None or data.traces is None):
        folder = Path(data.cache_dir).expanduser()
        if folder.exists() and not folder.is_dir():
            raise UserError(
                f"'data.cache_dir': {folder} is a file; collected data is cached in a folder"
            )


def check_dataset_folder(path: Path) -> None:
    """A folder given as the dataset must be the memory-mapped form (docs/data-formats.md):
    one line if it holds no ``metadata.json``; its arrays are checked when it is read."""
    problem = path_problem(path)
    if problem is not None:
        raise UserError(f"'data.dataset' {problem}")
    if not (path / METADATA).is_file() and minari_data_dir(path) is None:
        raise UserError(
            f"{path}: is a folder without {METADATA}; 'data.dataset' must be a .npz file or a "
            "dataset folder (.npy arrays and metadata.json, written by npcskills collect, or a "
            "Minari dataset: its folder or its data/ folder)"
        )


def check_input_file(path: Path, what: str, kinds: tuple[str, ...]) -> None:
    """``path`` names an existing file ending in one of ``kinds`` (one line if not)."""
    wanted = " or ".join(f"a {k} file" for k in kinds)
    problem = path_problem(path)
    if problem is not None:
        raise UserError(f"'{what}' {problem}")
    if path.is_dir():
        raise UserError(f"{path}: is a folder; '{what}' must be {wanted}")
    if not path.is_file():
        raise UserError(f"{path}: {not_a_file(path)} ('{what}' must be {wanted})")
    if path.suffix.lower() not in kinds:
        raise UserError(f"{path}: '{what}' must be {wanted}, not '{path.suffix or path.name}'")
    if path.suffix.lower() == ".npz":
        check_is_zip(path)


def value_at(config: Any, dotted: str) -> Any:
    """The value of dotted key ``dotted`` (``loop.value_steps``) of a config."""
    for part in dotted.split("."):
        config = getattr(config, part)
    return config
