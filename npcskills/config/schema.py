"""What a training config is: dataclasses in sections (the YAML file is them written out).

A config has a few top-level keys (``algorithm``, ``skills``, ``epsilon``, ``seed``,
``character``) and one section per part of the method: ``data`` (where D_O and D_E come
from), ``features`` (what each network sees), ``networks``, ``ratios`` (Phase 0, the
expert's ratios), ``loop`` (the DOI loop), ``extraction`` (weighted behaviour cloning),
``optimiser`` and ``experimental`` (mechanisms no shipped demo or benchmark uses). The
defaults are the values the demos train with; a demo config states only what is its own.
Each field's docstring is its reference (``npcskills init`` and docs/training.md quote
them). A config from before the sections (one flat mapping) maps through
:data:`FLAT_KEYS`. Reading and checking: :mod:`npcskills.config.loading`,
:mod:`npcskills.config.bounds`. This module does not import torch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

CONSTRAINT_TOLERANCE = 1.1
"""A skill's constraint counts as met when its unclipped phi_z <= 1.1 epsilon: the multiplier
step reacts to the excess after it happens, so the last iterate can sit a little above."""


@dataclass
class DataConfig:
    """Where the offline dataset D_O and the expert traces D_E come from."""

    dataset: str | None = None
    """Path to an offline dataset (.npz, or a folder of .npy arrays, which is memory-mapped).
    Null: collect one with ``behaviour``/``episodes``."""
    traces: str | None = None
    """Path to expert traces (.npz or .csv). Null: collect ``expert_episodes`` of the expert."""
    behaviour: str = "mixed"
    """Behaviour that fills a collected offline dataset."""
    episodes: int = 200
    """Episodes of a collected offline dataset."""
    expert_episodes: int = 20
    """Episodes of collected expert traces."""
    seed: int = 0
    """Seed of the offline collection."""
    expert_seed: int = 1
    """Seed of the expert-trace collection (differs from ``seed``, so the traces are not the
    expert episodes hidden in the offline data)."""
    cache_dir: str | None = None
    """Where collected data is cached by content; null: $XDG_CACHE_HOME/npcskills."""


@dataclass
class FeaturesConfig:
    """What each part of the method sees, by feature name."""

    expert: list[str] | None = None
    """Pi_E, what the imitation constraint sees; null: every feature the traces carry."""
    diversity: list[str] | None = None
    """Pi_D, what the skill discriminator sees; null: every observation feature."""
    policy: list[str] | None = None
    """The observation features each skill's policy reads, in this order: the exported
    asset's input columns (a studio's logs may hold world positions or contact columns a
    policy should not see); null: every observation feature."""
    history: int = 1
    """k, the frames each policy reads: the last k observations of ``features.policy``,
    oldest first, zeros before an episode's first frame (ML-Agents' Stacked Vectors; the
    asset's input is then k times as wide)."""


@dataclass
class NetworksConfig:
    """The sizes of the networks."""

    hidden: list[int] = field(default_factory=lambda: [128, 128])
    """Hidden layer sizes of the discriminators and value functions ([] makes them linear)."""
    policy_hidden: list[int] | None = field(default_factory=lambda: [256, 256])
    """Hidden layer sizes of the skill policies; null: the same as ``hidden``."""


@dataclass
class RatiosConfig:
    """Phase 0: the expert's occupancy ratios (SMODICE's state discriminator and KL dual)."""

    discriminator_steps: int = 500
    """State-discriminator gradient steps."""
    gradient_penalty: float = 10.0
    """Weight of the state discriminator's one-sided gradient penalty max(0, |grad| - 1)^2."""
    expert_value_steps: int = 1000
    """Expert value (KL dual) gradient steps."""
    gamma: float = 0.99
    """Discount factor of every value function (the expert's and the skills')."""
    log_ratio_clip: float | None = None
    """Clip log eta_z to [-c, c] where the ratios are used as weights (the skill
    discriminator, k-means and behaviour cloning); never in rewards, KL estimates and
    constraints. Null: no clipping."""


@dataclass
class LoopConfig:
    """The DOI loop: diversity under the skills' KL constraints (doi only)."""

    skill_init_steps: int = 200
    """Steps fitting the skill discriminator to a k-means partition of the diversity
    features before the loop (symmetry breaking; 0 starts from its random initialisation)."""
    outer_iterations: int = 18
    """K, the iterations of the alternating loop (fewer when loop.settle_iterations is set
    and the loop settles)."""
    settle_iterations: int = 0
    """Stop the loop early once, for this many iterations in a row, every skill's KL is
    within 1.1 epsilon and its ratios moved by less than 5% (total variation between
    consecutive iterations); 0 (the default): always run ``outer_iterations``
    (docs/training.md, "When training stops", says why it is off)."""
    value_steps: int = 300
    """Phase 1 gradient steps per outer iteration (warm-started)."""
    skill_steps: int = 100
    """Phase 2 skill-discriminator gradient steps per outer iteration."""
    discriminator_heads: int = 4
    """Skill-discriminator ensemble size; the diversity reward reads the heads' mean q."""
    lr_mu: float = 10.0
    """Gain of the multiplier step mu_z += lr_mu / 4 * s_z * e_z, e_z the KL's excess over
    epsilon relative to epsilon, bounded to [-1, 1], s_z an adaptive step size in (0, 1]
    (docs/method.md, "The multiplier step")."""
    mu_init: float = 0.0
    """Initial mu_z (sigma(0) = 0.5 weight on imitation)."""


ROW, EPISODE = "row", "episode"
WEIGHTS = (ROW, EPISODE)
NONE, TERMINAL_EPISODES = "none", "terminal_episodes"
LEAVE_OUT = (NONE, TERMINAL_EPISODES)
AUTO, HEAVIEST, LIKELY, MODE = "auto", "heaviest", "likely", "mode"
FOCUS = (AUTO, NONE, HEAVIEST, LIKELY, MODE)
FITTED, EXACT = "fitted", "exact"
ABSORBING_VALUES = (FITTED, EXACT)


@dataclass
class ExtractionConfig:
    """Policy extraction: each skill's policy by behaviour cloning of its weighted data."""

    steps: int = 6000
    """The weighted behaviour-cloning gradient steps of the skill policies (fewer when
    extraction.patience is set and the held-out loss stops falling)."""
    patience: int = 0
    """Stop behaviour cloning once the weighted loss on held-out episodes (the skill
    discriminator's) has not fallen by 0.1% for this many checks in a row; the policies
    then clone only the other episodes. 0 (the default): always run ``steps``, on every
    episode (docs/training.md, "When training stops", says why it is off)."""
    check_every: int = 250
    """Behaviour-cloning steps between two held-out checks."""
    weights: str = ROW
    """What each row is weighted by: ``row``, its skill's ratio (clipped by
    ``ratios.log_ratio_clip``); ``episode``, its skill's mean weight over the row's episode,
    so a skill clones whole episodes in the shares its ratios give them (docs/method.md,
    "Policy extraction")."""
    focus: str = AUTO
    """Which of a skill's episodes it clones: ``auto`` (the default), ``mode`` for doi and
    ``none`` for smodice and bc, which clone every weighted row as their papers do;
    ``none``, all its weighted episodes;
    ``heaviest``, its heaviest episodes that hold half its weight; ``likely``, twice during
    cloning (at 1/3 and 2/3 of the steps) the half of its weight whose episodes its policy
    explains best; ``mode``, of its heaviest episodes that hold 90% of its weight, those of
    one mode (split in two twice by each episode's mean and spread of observations and
    actions, the heavier side kept), less its episodes that hold under a tenth of its heaviest
    kept episode's weight. Each aims at a single gait rather than the average of several
    (docs/method.md, "Policy extraction")."""
    leave_out: str = NONE
    """Rows behaviour cloning gives weight 0 after ``weights``: ``none``; or
    ``terminal_episodes``, every row of an episode that ends in a terminal, where a terminal
    is a failure (a fall), not a goal (the ratios and every other phase still see them)."""


@dataclass
class OptimiserConfig:
    """How every network is optimised, and the compute it may use."""

    batch_size: int = 512
    """Minibatch size of every gradient step."""
    lr: float = 3e-4
    """Adam learning rate of every network."""
    threads: int = 1
    """torch intra-op threads (fixed, so that runs are reproducible)."""
    chunk_size: int = 16384
    """Rows per chunk in full-dataset passes."""


@dataclass
class ExperimentalConfig:
    """Mechanisms no shipped demo or benchmark uses; measured in docs/method.md, kept for
    experiments. Each is off at its default."""

    imitation_weight: float | None = None
    """Pin every sigma(mu_z) to this value in (0, 1] (no multiplier updates; doi only);
    null: learn them. 1 makes every skill the SMODICE expert (a test of the implementation)."""
    mu_kp: float = 0.0
    """Proportional gain of the multipliers (a PID Lagrangian, Stooke et al. 2020): the
    imitation logit is mu_z + mu_kp e_z (e_z as in ``loop.lr_mu``)."""
    mu_kd: float = 0.0
    """Derivative gain: mu_kd times the rise of e_z since the last iteration (rises only)."""
    disdain_beta: float = 0.0
    """Weight of the DISDAIN bonus in the diversity reward (needs ``loop.discriminator_heads``
    of 2 or more)."""
    policy_selection_episodes: int = 0
    """Episodes per skill with which a run that has a character rolls out snapshots of its
    policies (at 1/2, 2/3, 5/6 and the end of extraction) and keeps, per skill, the one that
    keeps the task and moves most like its ratios (docs/method.md, "Policy extraction");
    0: the last step's policies, as a run from files always has."""
    absorbing_value: str = FITTED
    """V(s_abs) of data with terminals: ``fitted``, the value network's output like any
    state's; ``exact``, the KL dual's minimiser given the terminal rows' values, so the
    absorbing mass is gamma / (1 - gamma) times the mass entering it (docs/method.md,
    "Terminals"; measured in docs/results/2026-12-21-absorbing-value.md)."""


@dataclass
class TrainConfig:
    """Everything a training run depends on (docs/method.md names the symbols)."""

    algorithm: str = "doi"
    """doi: diverse skills under KL constraints; smodice: every skill an independent SMODICE
    expert (own seeds; the seed-noise floor of diversity); bc: behaviour cloning of all data."""
    skills: int = 5
    """|Z|, the number of skills."""
    epsilon: float = 1.0
    """The KL budget: each skill keeps KL(d_z || d_E) <= epsilon."""
    seed: int = 0
    """Fixes network initialisation and minibatch sampling."""
    character: str | None = None
    """Built-in character the data comes from (needed to collect and to evaluate); null for
    a game's own files, whose metadata then supplies names and bounds."""
    data: DataConfig = field(default_factory=DataConfig)
    """Where the offline dataset and the expert traces come from."""
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    """Which features the imitation constraint, the skill discriminator and the policies see."""
    networks: NetworksConfig = field(default_factory=NetworksConfig)
    """Hidden sizes of the networks."""
    ratios: RatiosConfig = field(default_factory=RatiosConfig)
    """Phase 0: the expert's ratios."""
    loop: LoopConfig = field(default_factory=LoopConfig)
    """The DOI loop (doi only)."""
    extraction: ExtractionConfig = field(default_factory=ExtractionConfig)
    """Policy extraction by weighted behaviour cloning."""
    optimiser: OptimiserConfig = field(default_factory=OptimiserConfig)
    """Minibatches, learning rate, threads."""
    experimental: ExperimentalConfig = field(default_factory=ExperimentalConfig)
    """Mechanisms kept for experiments (off by default)."""

    def focus_rule(self) -> str:
        """The rule behaviour cloning keeps a skill's episodes by: ``extraction.focus``, or
        for ``auto`` the algorithm's (``mode`` for doi, ``none`` for the baselines)."""
        focus = self.extraction.focus
        return focus if focus != AUTO else (MODE if self.algorithm == "doi" else NONE)

    def policy_layers(self) -> list[int]:
        """The skill policies' hidden sizes: ``networks.policy_hidden``, or ``hidden``."""
        net = self.networks
        return list(net.policy_hidden if net.policy_hidden is not None else net.hidden)


SECTIONS = ("data", "features", "networks", "ratios", "loop", "extraction", "optimiser",
            "experimental")


# -- configs from before the sections ------------------------------------------------------
def _choice(on: str, off: str) -> Callable[[Any], Any]:
    return lambda value: {True: on, False: off}.get(value, value) if isinstance(value, bool) \
        else value


FLAT_KEYS: dict[str, tuple[str, Callable[[Any], Any] | None]] = {
    "expert_features": ("features.expert", None),
    "diversity_features": ("features.diversity", None),
    "policy_features": ("features.policy", None),
    "history": ("features.history", None),
    "hidden": ("networks.hidden", None),
    "policy_hidden": ("networks.policy_hidden", None),
    "discriminator_steps": ("ratios.discriminator_steps", None),
    "gradient_penalty": ("ratios.gradient_penalty", None),
    "expert_value_steps": ("ratios.expert_value_steps", None),
    "gamma": ("ratios.gamma", None),
    "log_ratio_clip": ("ratios.log_ratio_clip", None),
    "skill_init_steps": ("loop.skill_init_steps", None),
    "outer_iterations": ("loop.outer_iterations", None),
    "value_steps": ("loop.value_steps", None),
    "skill_steps": ("loop.skill_steps", None),
    "disdain_heads": ("loop.discriminator_heads", None),
    "lr_mu": ("loop.lr_mu", None),
    "mu_init": ("loop.mu_init", None),
    "policy_steps": ("extraction.steps", None),
    "policy_episode_weights": ("extraction.weights", _choice(EPISODE, ROW)),
    "policy_skip_terminal_episodes": ("extraction.leave_out", _choice(TERMINAL_EPISODES, NONE)),
    "batch_size": ("optimiser.batch_size", None),
    "lr": ("optimiser.lr", None),
    "threads": ("optimiser.threads", None),
    "chunk_size": ("optimiser.chunk_size", None),
    "imitation_weight": ("experimental.imitation_weight", None),
    "mu_kp": ("experimental.mu_kp", None),
    "mu_kd": ("experimental.mu_kd", None),
    "disdain_beta": ("experimental.disdain_beta", None),
    "policy_selection_episodes": ("experimental.policy_selection_episodes", None),
}
"""Every key of the flat configs before the sections -> its place now (and how its value
reads there: the two switches became choices)."""

ADDED_SINCE_FLAT: dict[str, Any] = {"loop.settle_iterations": 0, "extraction.patience": 0,
                                     "extraction.focus": NONE}
"""Keys added since the flat form, and the value that means what a flat config meant: a
flat config (and every run directory that holds one) stops nowhere early."""
