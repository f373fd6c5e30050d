"""The trainer: SMODICE expert ratios, the DOI alternating loop, weighted behaviour cloning.

One flat class. Its position in the schedule (``phase``, ``step``, ``iteration``) is part of
its state, so :meth:`state_dict` taken between any two gradient steps resumes exactly.
Symbols follow docs/method.md; what differs between algorithms is their record in
:mod:`npcskills.train.algorithms`. Shapes: ``N`` offline transitions, ``T`` expert states,
``Z`` skills, ``M`` expert-value members (1, or Z for ``smodice``), ``K`` discriminator
heads, ``B`` a minibatch, ``D`` observation width, ``E``/``Dv`` expert/diversity widths.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from npcskills.errors import UserError
from npcskills.stacking import episode_steps, frame_rows
from npcskills.train import dice
from npcskills.train.algorithms import ALGORITHMS, PHASES
from npcskills.train.config import CONSTRAINT_TOLERANCE, TrainConfig
from npcskills.train.data import PreparedData
from npcskills.train.diagnostics import terminal_episode_rows
from npcskills.train.networks import EnsembleMLP, TanhGaussianPolicies
from npcskills.train.rows import Rows, affine, in_chunks
from npcskills.train.selection import snapshot_steps

__all__ = ["PHASES", "SkillTrainer", "StepReport", "TrainingDiverged", "kmeans_labels"]

LOSS_LIMIT = 1e8
HOLDOUT_SHARE = 0.1
"""Share of the offline episodes the skill discriminator never trains on; ``skill_accuracy``
is scored on them (scored on its own training rows it flatters the discriminator)."""
EPSILON_FLOOR = 0.05  # the PID terms' scale for epsilon near 0 (nats)
MU_LIMIT = 5.0  # |mu_z| bound: sigma(mu) in [0.0067, 0.9933], so R_z / sigma(mu) stays finite


class TrainingDiverged(RuntimeError):
    """A loss became NaN/inf or exploded; the message names phase, step and value."""


@dataclass(frozen=True)
class StepReport:
    phase: str
    iteration: int
    loss: float


class SkillTrainer:
    def __init__(self, config: TrainConfig, data: PreparedData) -> None:
        self.config = config
        self.algorithm = ALGORITHMS[config.algorithm]
        torch.manual_seed(config.seed)
        self.generator = torch.Generator().manual_seed(config.seed + 1)
        ds = data.dataset
        meta = ds.metadata
        low, high = np.array(meta.action_low), np.array(meta.action_high)
        self.action_center = ((high + low) / 2).astype(np.float32)
        self.action_half = ((high - low) / 2).astype(np.float32)
        # The offline data as Rows (npcskills/train/rows.py): gathered per minibatch and read
        # in chunks for full-dataset passes, never copied whole (the dataset may be mapped).
        self.obs = Rows(ds.observations, data.normalise)  # [N, D]
        self.next_obs = Rows(ds.next_observations, data.normalise)  # [N, D]
        self.unit_actions = Rows(ds.actions, affine(self.action_center, self.action_half))  # [N, A]
        self.skill_in = self.obs.select(data.diversity_columns)  # [N, Dv], q's input
        self.skill_fit_rows, self.skill_holdout_rows = holdout_split(
            ds.episode_ids, HOLDOUT_SHARE, config.seed
        )  # [N_fit], [N_held]: whole episodes, so neighbouring rows do not leak
        self.initial_index = torch.from_numpy(ds.episode_starts)  # [episodes]
        self.expert_columns = torch.from_numpy(data.expert_columns)
        self.diversity_columns = torch.from_numpy(data.diversity_columns)
        self._policy_input_rows(ds, data)
        n = len(self.obs)
        z, h = config.skills, list(config.hidden)
        self.n = n
        self._absorbing_rows(ds, data)
        self.policy_skipped = self._skipped_policy_rows(ds, data)  # [N] bool, or None
        # policy_episode_weights: each row's episode, 0..E-1 (a new one where frame_steps
        # restarts), and the BC log-weights derived from the final ratios on the policy
        # phase's first step (never saved)
        self.policy_episode = (
            torch.from_numpy(np.cumsum(self.frame_steps == 0) - 1)
            if config.policy_episode_weights else None
        )
        self._episode_log_weights: Tensor | None = None  # [Z, N]
        self.members = z if self.algorithm.member_per_skill else 1
        # one state discriminator per expert-value member: smodice's members are independent
        # SMODICE experts from R_E on (own initialisation and minibatches)
        self.state_disc = EnsembleMLP(self.members, self.expert.shape[1], h, 1)
        self.expert_value = EnsembleMLP(self.members, self.value_in.width, h, 1)
        self.values = EnsembleMLP(z, self.value_in.width, h, 1)
        self.skill_disc = EnsembleMLP(config.disdain_heads, len(data.diversity_columns), h, z)
        self.policies = TanhGaussianPolicies(
            z, self.policy_width, self.unit_actions.width, config.policy_layers()
        )
        self.modules: dict[str, nn.Module] = {
            "state_disc": self.state_disc,
            "expert_value": self.expert_value,
            "values": self.values,
            "skill_disc": self.skill_disc,
            "policies": self.policies,
        }
        self.optimizers = {
            name: torch.optim.Adam(module.parameters(), lr=config.lr)
            for name, module in self.modules.items()
        }
        self.mu = torch.full((z,), float(config.mu_init))  # [Z], the logit of w in use
        self.mu_integral = self.mu.clone()  # [Z], the gradient-step (integral) part of mu
        self.last_error: Tensor | None = None  # [Z], (phi - eps) / eps of the last iteration
        self.mu_scale = torch.ones(z)  # [Z], each multiplier's step size (dice.step_scale)
        r = self.rows
        self.reward_expert = torch.zeros(self.members, r)  # [M, R], R_E(s) = D(Pi_E(s))
        self.log_eta_expert = torch.zeros(self.members, r)  # [M, R]
        self.log_eta = torch.zeros(z, r)  # [Z, R], unclipped
        self.ratio_weights = self.imitation_weights().clone()  # [Z], the w behind log_eta
        # each skill's ratios at its last loop iterate within budget (the rows of skills
        # never within are unused): the fall-back of _settle; which iterate, from history
        self.feasible_log_eta: Tensor | None = None  # [Z, R]
        self.phase, self.step, self.iteration = self.algorithm.phases[0], 0, 0
        self.expert_accuracy = math.nan
        self.history: list[dict[str, float]] = []
        self.skill_labels: Tensor | None = None  # [N] k-means partition, for skill_init
        self._reward: Tensor | None = None  # [Z, N] Phase-1 reward, derived, not saved
        # snapshots of the policies for selection by rollouts (npcskills/train/selection.py)
        self.snapshot_marks = (
            snapshot_steps(config.policy_steps) if config.policy_selection_episodes else ()
        )
        self.policy_snapshots: dict[int, dict[str, Tensor]] = {}
        self._recent: list[float] = []

    def _policy_input_rows(self, ds: Any, data: PreparedData) -> None:
        """What the policies read: ``policy_features`` of the last ``history`` frames, gathered
        per minibatch by index (:meth:`policy_inputs`), never stacked for the whole data."""
        self.policy_columns = torch.from_numpy(data.policy_columns)  # [P]
        self.policy_history = data.history  # k frames per input
        self.frame_steps = episode_steps(ds.episode_ids)  # (N,) step within the episode
        zero = data.normalise(np.zeros((1, len(data.obs_mean)), dtype=np.float32))[0]
        # a frame before the episode's start is zeros in the character's units (ML-Agents'
        # StackingSensor), so normalised it is -mean / std, as the exported graph sees it
        self.policy_pad = torch.from_numpy(zero[data.policy_columns])  # [P]
        self.policy_width = self.policy_history * len(data.policy_columns)  # k * P
        every = np.arange(self.obs.width)
        self.policy_reads_all = bool(np.array_equal(data.policy_columns, every))

    def policy_inputs(self, rows: Tensor) -> Tensor:
        """The normalised policy inputs of offline ``rows`` (any shape S): [*S, k * P], each
        row's last k frames of the policy features, oldest first (npcskills.stacking)."""
        if self.policy_history == 1:  # one frame: a plain gather (measured 6% of a BC step
            # at walker size for the general path below; benchmarks/policy_inputs.py)
            frame = self.obs.gather(rows)  # [*S, D]
            return frame if self.policy_reads_all else frame[..., self.policy_columns]
        source = torch.from_numpy(frame_rows(rows.numpy(), self.frame_steps, self.policy_history))
        frames = self.obs.gather(source.clamp_min(0))[..., self.policy_columns]  # [*S, k, P]
        frames = torch.where((source >= 0)[..., None], frames, self.policy_pad)
        return frames.reshape(*rows.shape, self.policy_width)

    def _skipped_policy_rows(self, ds: Any, data: PreparedData) -> Tensor | None:
        """The rows behaviour cloning leaves out, [N] bool: with
        ``policy_skip_terminal_episodes``, every row of an episode that ends in a terminal;
        None when it is off or nothing terminates."""
        if not self.config.policy_skip_terminal_episodes:
            return None
        skipped = terminal_episode_rows(ds.episode_ids, ds.terminals)
        if skipped.all():
            raise UserError(
                f"{data.dataset_path}: every episode ends in a terminal, so "
                "'policy_skip_terminal_episodes: true' would leave behaviour cloning no rows"
            )
        return torch.from_numpy(skipped) if skipped.any() else None

    def _absorbing_rows(self, ds: Any, data: PreparedData) -> None:
        """The value and discriminator data, with terminals made into an absorbing state.

        A terminal transition s -> s' leads into an absorbing state s_abs that loops on itself
        (Kostrikov et al., ICLR 2019, "Discriminator-Actor-Critic"): it becomes s -> s_abs with
        a bootstrapped V(s_abs), and s_abs enters the offline data as one row standing for
        ``absorbing_count`` identical self-loops (every terminated episode padded to the
        longest episode's length). R_E(s_abs) is learned by the state discriminator like any
        state's (the expert never reaches it), and V(s_abs) is fitted on that whole mass, so
        the weights of the rare terminal rows are well determined (docs/method.md,
        "Terminals"). Rows: ``R = N + 1`` (the absorbing row last) when the data has
        terminals, else ``R = N`` and the data are as they were.
        """
        n = self.n
        terminals = torch.from_numpy(ds.terminals)  # [N] bool
        count = absorbing_count(ds.episode_ids, ds.terminals)
        self.absorbing = count
        self.rows = n + (1 if count else 0)
        expert = torch.from_numpy(data.expert_states)  # [T, E]
        own = self.obs.select(data.expert_columns)  # [N, E]
        if not count:
            self.value_in, self.value_next_in = self.obs, self.next_obs  # [N, D]
            self.not_done = (~terminals).float()  # [N]
            self.disc_in, self.expert = own, expert  # [N, E], [T, E]
            self.log_count: Tensor | None = None
            return
        self.value_in = self.obs.with_absorbing()  # [R, D + 1], features 0 and flag 1 last
        # a terminal transition enters s_abs
        self.value_next_in = self.next_obs.with_absorbing(redirect=ds.terminals)  # [R, D + 1]
        self.not_done = torch.ones(self.rows)  # [R]: s_abs bootstraps, terminals lead into it
        self.disc_in = own.with_absorbing()  # [R, E + 1]
        self.expert = torch.cat([expert, torch.zeros(len(expert), 1)], dim=1)  # [T, E + 1]
        log_count = torch.zeros(self.rows)
        log_count[n] = math.log(count)
        self.log_count = log_count  # [R]

    # -- schedule ----------------------------------------------------------------------------
    def phase_steps(self, phase: str) -> int:
        """Gradient steps of ``phase`` over the whole run."""
        c = self.config
        return {
            "discriminator": c.discriminator_steps,
            "expert_value": c.expert_value_steps,
            "skill_init": c.skill_init_steps,
            "loop": c.outer_iterations * (c.value_steps + c.skill_steps),
            "policy": c.policy_steps,
        }[phase]

    def total_steps(self) -> int:
        return sum(self.phase_steps(p) for p in self.algorithm.phases)

    def steps_done(self) -> int:
        c = self.config
        done = 0
        for phase in self.algorithm.phases:
            if phase == self.phase:
                if phase == "loop":
                    done += self.iteration * (c.value_steps + c.skill_steps)
                return done + self.step
            done += self.phase_steps(phase)
        return done

    def run(
        self,
        on_step: Callable[[StepReport], None] = lambda r: None,
        on_boundary: Callable[[], None] = lambda: None,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> bool:
        """Train until done (True) or until ``should_stop`` (False, between two steps).

        ``on_boundary`` is called at every phase end and after every outer iteration: the
        moments to write a checkpoint.
        """
        c = self.config
        while self.phase != "done":
            if should_stop():
                return False
            if self.phase == "discriminator":
                if self.step < c.discriminator_steps:
                    self._report(self._discriminator_step(), on_step)
                    continue
                self._finish_discriminator()
                self._enter_next()
            elif self.phase == "expert_value":
                if self.step < c.expert_value_steps:
                    self._report(self._expert_value_step(), on_step)
                    continue
                self._finish_expert_value()
                self._enter_next()
            elif self.phase == "skill_init":
                if self.step < c.skill_init_steps:
                    self._report(self._skill_init_step(), on_step)
                    continue
                self._enter_next()
            elif self.phase == "loop":
                if self.iteration >= c.outer_iterations:
                    self._settle()
                    self._enter_next()
                elif self.step < c.value_steps:
                    self._report(self._value_step(), on_step)
                    if self.step == c.value_steps:
                        self._update_ratios()
                    continue
                elif self.step < c.value_steps + c.skill_steps:
                    if self.step == 0 and c.value_steps == 0:
                        self._update_ratios()
                    self._report(self._skill_step(), on_step)
                    continue
                else:
                    if c.value_steps == 0 and c.skill_steps == 0:
                        self._update_ratios()
                    self._finish_iteration()
            elif self.phase == "policy":
                if self.step < c.policy_steps:
                    self._report(self._policy_step(), on_step)
                    if self.step in self.snapshot_marks:
                        self.policy_snapshots[self.step] = {
                            k: v.detach().clone() for k, v in self.policies.state_dict().items()
                        }
                    continue
                self._enter_next()
            on_boundary()
        return True

    def _enter_next(self) -> None:
        self.phase, self.step = self.algorithm.next_phase(self.phase), 0
        self._recent = []

    def _report(self, loss: float, on_step: Callable[[StepReport], None]) -> None:
        if not math.isfinite(loss) or abs(loss) > LOSS_LIMIT:
            raise TrainingDiverged(
                f"the {self.phase} loss is {loss:g} at step {self.step}"
                + (f" of outer iteration {self.iteration}" if self.phase == "loop" else "")
                + "; lower 'lr' or check the data"
            )
        self.step += 1
        self._recent = (self._recent + [loss])[-50:]
        on_step(StepReport(self.phase, self.iteration, loss))

    # -- sampling ----------------------------------------------------------------------------
    def _indices(self, members: int, population: int) -> Tensor:
        """[members, B] row indices; the whole population when B >= its size (exact)."""
        b = self.config.batch_size
        if b >= population:
            return torch.arange(population).expand(members, population)
        return torch.randint(population, (members, b), generator=self.generator)

    def _initial_states(self, members: int) -> Tensor:
        pick = self._indices(members, len(self.initial_index))
        return self.value_in.gather(self.initial_index[pick])  # [members, B0, D]

    def _virtual_rows(self, members: int) -> tuple[Tensor, Tensor | None]:
        """[members, B] rows of the value data, drawn uniformly over the rows they stand for
        (the absorbing row with its multiplicity), and their log-multiplicities for the dual
        (None: drawn, each counts once). The whole data when B covers it (exact)."""
        b, total = self.config.batch_size, self.n + self.absorbing
        if b >= total:
            rows = torch.arange(self.rows).expand(members, self.rows)
            return rows, None if self.log_count is None else self.log_count[rows]
        return self._draw_virtual(members, b), None

    def _draw_virtual(self, members: int, b: int) -> Tensor:
        """[members, b] rows drawn uniformly over the N + A rows the data stands for: a draw
        past the offline rows is the absorbing row (the last)."""
        draw = torch.randint(self.n + self.absorbing, (members, b), generator=self.generator)
        return draw.clamp(max=self.rows - 1)

    # -- Phase 0: the expert ratios ----------------------------------------------------------
    def _disc_logits(self, x: Tensor) -> Tensor:
        logits: Tensor = self.state_disc(x)[..., 0]  # [B, E] or [M, B, E] -> [M, B]
        return logits

    def _discriminator_step(self) -> float:
        b, m = self.config.batch_size, self.members
        expert = self.expert[torch.randint(len(self.expert), (m, b), generator=self.generator)]
        offline = self.disc_in.gather(self._draw_virtual(m, b))  # [M, B, E]
        bce = (
            F.softplus(-self._disc_logits(expert)).mean(dim=1)
            + F.softplus(self._disc_logits(offline)).mean(dim=1)
        )  # [M]
        alpha = torch.rand(m, b, 1, generator=self.generator)
        mix = (alpha * expert + (1 - alpha) * offline).requires_grad_(True)
        (grad,) = torch.autograd.grad(self._disc_logits(mix).sum(), mix, create_graph=True)
        # one-sided (a Lipschitz bound, Petzka et al., ICLR 2018): the two-sided WGAN-GP form
        # (norm - 1)^2 also pushes small slopes up to 1, which held the logits far from
        # log(d_E / d_O) (mean error 0.21 in log units on a 40-state table; docs/method.md)
        penalty = self.config.gradient_penalty * (F.relu(grad.norm(dim=-1) - 1) ** 2).mean(dim=1)
        loss = (bce + penalty).sum()
        self._apply("state_disc", loss, self._annealed(self.config.discriminator_steps))
        return float(loss.detach()) / m

    @torch.no_grad()
    def _chunked(self, fn: Callable[[Tensor], Tensor], x: Tensor | Rows) -> Tensor:
        """fn over the rows of x in chunks, concatenated along the last dim's predecessor."""
        parts = [fn(chunk) for chunk in in_chunks(x, self.config.chunk_size)]
        return torch.cat(parts, dim=-1)

    @torch.no_grad()
    def _finish_discriminator(self) -> None:
        self.reward_expert = self._chunked(self._disc_logits, self.disc_in)  # [M, R]
        expert_hits = (self._chunked(self._disc_logits, self.expert) > 0).float().mean()
        offline_hits = (self.reward_expert[:, : self.n] < 0).float().mean()
        self.expert_accuracy = float((expert_hits + offline_hits) / 2)

    @torch.no_grad()
    def offline_kl_to_expert(self) -> float:
        """KL(d_O || d_E) estimated as uniform weights would score it: the mean of -log eta_E
        over the rows the data stands for (the absorbing row with its multiplicity, as every
        KL estimate here), averaged over the expert members. A plain mean over the rows
        ignored that multiplicity and went negative on data with terminals (walker -0.13)."""
        log_eta_e = self.log_eta_expert
        kl = dice.kl_estimate(torch.zeros_like(log_eta_e), log_eta_e, self.log_count)  # [M]
        return float(kl.mean())

    @torch.no_grad()
    def expert_state_rewards(self) -> Tensor:
        """R_E of the expert traces' states, [M, T]."""
        return self._chunked(self._disc_logits, self.expert)

    def _values_of(self, module: nn.Module, states: Tensor) -> Tensor:
        out: Tensor = module(states)[..., 0]
        return out  # [members, B, D] -> [members, B]

    def _dual_step(
        self, name: str, module: nn.Module, reward: Tensor, lr_scale: float = 1.0
    ) -> float:
        """One KL-dual step for ``module``'s members; reward: [members, R]."""
        members = reward.shape[0]
        idx, log_count = self._virtual_rows(members)  # [members, B]
        e = dice.advantages(
            torch.gather(reward, 1, idx),
            self._values_of(module, self.value_in.gather(idx)),
            self._values_of(module, self.value_next_in.gather(idx)),
            self.not_done[idx],
            self.config.gamma,
        )
        loss = dice.kl_dual_loss(
            e, self._values_of(module, self._initial_states(members)), self.config.gamma,
            log_count,
        ).sum()
        self._apply(name, loss, lr_scale)
        return float(loss.detach()) / members

    def _expert_value_step(self) -> float:
        return self._dual_step(
            "expert_value", self.expert_value, self.reward_expert,
            self._annealed(self.config.expert_value_steps),
        )

    def _annealed(self, steps: int) -> float:
        """The learning-rate factor of Phase 0's fits at this step: 1 for the first half, then
        linearly down to 1/steps at the last step. Phase 0's ratios are read off the final
        iterate, and a constant rate leaves it jittering about the optimum (a 3-4% ratio error
        from the value fit alone at the defaults; docs/method.md). A function of the step, so
        a resumed run anneals exactly as an uninterrupted one."""
        return min(1.0, 2.0 * (steps - self.step) / steps)

    @torch.no_grad()
    def _all_log_ratios(self, module: nn.Module, reward: Tensor) -> Tensor:
        """log eta over the whole dataset for every member of ``module``; [members, R]."""
        v = self._chunked(lambda s: self._values_of(module, s), self.value_in)
        v_next = self._chunked(lambda s: self._values_of(module, s), self.value_next_in)
        # in place: at 10M rows every [Z, N] temporary is 200 MB (benchmarks/big_data.py)
        e = dice.advantages(reward, v, v_next, self.not_done, self.config.gamma, inplace=True)
        return dice.log_ratios(e, self.log_count, inplace=True)

    def weight_log_ratios(self, log_eta: Tensor) -> Tensor:
        """The log-weights that the skill discriminator, k-means and BC use: ``log_eta``
        clipped to [-c, c] after normalisation with ``log_ratio_clip`` c (so mean(eta) may
        leave 1; a weighted mean's optimum does not depend on the weights' scale), else
        ``log_eta`` itself. Rewards, KL estimates and constraints always use the unclipped
        ratios, so a clip cannot make a constraint look met."""
        clip = self.config.log_ratio_clip
        return log_eta if clip is None else log_eta.clamp(-clip, clip)

    def _finish_expert_value(self) -> None:
        self.log_eta_expert = self._all_log_ratios(self.expert_value, self.reward_expert)
        start = self.algorithm.skill_ratios
        if start == "members":
            self.log_eta = self.log_eta_expert.clone()
        elif start == "uniform":
            self.log_eta = torch.zeros_like(self.log_eta)
        else:
            self.log_eta = self.log_eta_expert.expand_as(self.log_eta).clone()
        if self.algorithm.doi_loop:
            self._warm_start_values()

    @torch.no_grad()
    def _warm_start_values(self) -> None:
        """Start every V_z at exactly 0 (the last layer zeroed; the hidden layers keep their
        random features, so gradients still reach them). The Phase-1 reward already holds
        log eta_E, so with V_z = 0 the first ratios are eta_E: every skill begins as the
        SMODICE expert. Copying V_E instead would count the expert shaping twice (ratios
        sharper than eta_E; docs/method.md)."""
        last = self.values.net[-1]
        for param in last.parameters():
            param.zero_()

    # -- the DOI loop ------------------------------------------------------------------------
    def imitation_weights(self) -> Tensor:
        fixed = self.algorithm.imitation_weight
        if fixed is None:
            fixed = self.config.imitation_weight
        if fixed is None:
            return torch.sigmoid(self.mu)
        return torch.full_like(self.mu, fixed)

    @torch.no_grad()
    def skill_log_probs(self, rows: Tensor | None = None) -> Iterator[Tensor]:
        """log q(z | Pi_D(s)) of every head, [K, C, Z] per chunk of C offline rows (all of
        them in order, or ``rows``): never [K, N, Z] at once."""
        for x in self.skill_in.chunks(self.config.chunk_size, rows):
            yield F.log_softmax(self.skill_disc(x), dim=-1)

    @torch.no_grad()
    def phase1_reward(self) -> Tensor:
        """R_z(s, a) for every skill and sample, [Z, R] (q and mu are fixed in Phase 1).
        The absorbing state has no diversity features: its r_div is 0 (q uniform)."""
        z = self.config.skills
        parts = []
        for log_q_heads in self.skill_log_probs():  # [K, C, Z]
            log_q = torch.logsumexp(log_q_heads, dim=0) - math.log(log_q_heads.shape[0])  # mean q
            r_div = dice.diversity_reward(log_q, z).T  # [Z, C]
            if self.config.disdain_beta > 0 and log_q_heads.shape[0] > 1:
                r_div = r_div + self.config.disdain_beta * dice.disdain_bonus(log_q_heads)
            parts.append(r_div)
        r_div = F.pad(torch.cat(parts, dim=1), (0, self.rows - self.n))  # [Z, R]
        w = self.imitation_weights()[:, None]  # [Z, 1]
        # The Lagrangian of Phase 3, (1 - w) E[r_div] + w (epsilon - KL(d_z || d_E)), is
        # (1 - w) E[r_div] + w E[log eta_E] - w KL(d_z || d_O): the KL to d_O carries the
        # weight w, so the KL dual (unit weight) takes the reward R_z / w. With unit weight
        # instead, the diversity term can never outweigh the KL to d_O and the skills collapse
        # onto one another (measured on the runner: skill accuracy 1/|Z| throughout).
        return ((1 - w) * r_div + w * self.log_eta_expert[0]) / w

    def _value_step(self) -> float:
        if self._reward is None:
            self._reward = self.phase1_reward()
        return self._dual_step("values", self.values, self._reward)

    def _update_ratios(self) -> None:
        if self._reward is None:
            self._reward = self.phase1_reward()
        self.log_eta = self._all_log_ratios(self.values, self._reward)
        self.ratio_weights = self.imitation_weights().clone()

    def _fit_rows(self) -> Tensor:
        """[B] rows for a skill-discriminator step, never from the held-out episodes."""
        rows = self.skill_fit_rows
        return rows[self._indices(1, len(rows))[0]]

    def _skill_init_step(self) -> float:
        """Symmetry breaking: fit q to a k-means partition of the diversity features.

        With every eta_z equal to eta_E, the Phase-2 objective is maximised by a uniform q,
        so training q from a random start erases the only asymmetry between skills and the
        skills never separate (measured: skill accuracy stays at 1/|Z|). Starting q on a
        partition of the data gives the alternating loop something to amplify or undo.
        """
        if self.skill_labels is None:
            self.skill_labels = kmeans_labels(
                self.skill_in,
                self.config.skills,
                self.generator,
                weights=self.weight_log_ratios(self.log_eta_expert[0])[self.skill_fit_rows].exp(),
                rows=self.skill_fit_rows,
                chunk=self.config.chunk_size,
            )
        idx = self._fit_rows()  # [B]
        logits = self.skill_disc(self.skill_in.gather(idx))  # [K, B, Z]
        labels = self.skill_labels[idx].expand(logits.shape[0], -1)  # [K, B]
        loss = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), labels.reshape(-1))
        self._apply("skill_disc", loss)
        return float(loss.detach())

    def _skill_step(self) -> float:
        idx = self._fit_rows()  # [B]
        log_q = F.log_softmax(self.skill_disc(self.skill_in.gather(idx)), dim=-1)
        weights = self.weight_log_ratios(self.log_eta[:, idx]).exp().T  # [B, Z], constants
        loss = -(weights[None] * log_q).mean(dim=1).mean()  # mean over heads and 1/|Z| * sum_z
        self._apply("skill_disc", loss)
        return float(loss.detach())

    @torch.no_grad()
    def kl_estimates(self) -> Tensor:
        """phi_z against the expert ratios; for smodice against the members' mean ratio."""
        if self.algorithm.kl_reference == "members_mean":
            reference = torch.logsumexp(self.log_eta, dim=0) - math.log(len(self.log_eta))
        else:
            reference = self.log_eta_expert[0]
        return dice.kl_estimate(self.log_eta, reference, self.log_count)

    @torch.no_grad()
    def _finish_iteration(self) -> None:
        phi = self.kl_estimates()
        # recorded before the multiplier step: the weights beside phi are those behind it
        self.history.append(self.iteration_metrics(phi))
        ok = torch.tensor(self._within(self.history[-1]))  # [Z], the rule ratio_iterations reads
        if bool(ok.any()):
            if self.feasible_log_eta is None:
                self.feasible_log_eta = self.log_eta.clone()
            else:
                self.feasible_log_eta[ok] = self.log_eta[ok]
        if self.config.imitation_weight is None:
            self._multiplier_step(phi)
        self.iteration += 1
        self.step = 0
        self._reward = None

    def _within(self, row: dict[str, float]) -> list[bool]:
        """Per skill, whether a metrics row's KL is within CONSTRAINT_TOLERANCE x epsilon."""
        bound = CONSTRAINT_TOLERANCE * self.config.epsilon
        return [row[f"train/kl/{z}"] <= bound for z in range(self.config.skills)]

    def ratio_iterations(self) -> list[int]:
        """The loop iteration (from 0, as in metrics.jsonl) whose ratios each skill's policy
        trains on: the last, or, when the last was above budget, the skill's last iteration
        within it (:meth:`_settle`); -1 before any iteration. Derived from the history."""
        last = len(self.history) - 1
        within = [self._within(row) for row in self.history]
        out = []
        for z in range(self.config.skills):
            ok = [i for i in range(last + 1) if within[i][z]]
            out.append(ok[-1] if last >= 0 and not within[last][z] and ok else last)
        return out

    @torch.no_grad()
    def _settle(self) -> None:
        """At the loop's end, a skill above CONSTRAINT_TOLERANCE x epsilon falls back to its
        last iterate within the budget (its ratios and the weight behind them), when it had
        one. The multipliers do not always settle: on the walker demo one skill's KL swung
        0.06 <-> 7.8 between consecutive iterations to the end (docs/method.md, "The
        multiplier step", before the step sizes adapted); keeping a feasible iterate is the
        usual answer of constrained optimisation to iterates that oscillate about the
        boundary."""
        last = len(self.history) - 1
        for z, it in enumerate(self.ratio_iterations()):
            if it != last:
                assert self.feasible_log_eta is not None
                self.log_eta[z] = self.feasible_log_eta[z]
                self.ratio_weights[z] = self.history[it][f"train/imitation_weight/{z}"]
        self.feasible_log_eta = None  # [Z, R] freed before the policies train

    def _multiplier_step(self, phi: Tensor) -> None:
        """The preconditioned, bounded step of ``dice.multiplier_step`` with each skill's
        adaptive step size (the integral), plus the PID Lagrangian's proportional and
        derivative terms (Stooke, Achiam and Abbeel, ICML 2020) on the same relative excess
        (docs/method.md, "The multiplier step")."""
        c = self.config
        error = dice.relative_excess(phi, c.epsilon, EPSILON_FLOOR)  # [Z]
        self.mu_scale = dice.step_scale(self.mu_scale, error, self.last_error)
        integral = dice.multiplier_step(self.mu_integral, error, c.lr_mu, self.mu_scale)
        self.mu_integral = integral.clamp(-MU_LIMIT, MU_LIMIT)
        rise = (error - self.last_error).clamp_min(0) if self.last_error is not None else 0.0
        self.last_error = error
        mu = self.mu_integral + c.mu_kp * error + c.mu_kd * rise
        self.mu = mu.clamp(-MU_LIMIT, MU_LIMIT)

    def iteration_metrics(self, phi: Tensor) -> dict[str, float]:
        metrics: dict[str, float] = {"iteration": float(self.iteration)}
        weights = self.ratio_weights
        used = self.weight_log_ratios(self.log_eta)
        ess = dice.effective_sample_size(used[:, : self.n])  # of the rows BC trains on
        for z in range(self.config.skills):
            metrics[f"train/kl/{z}"] = float(phi[z])
            metrics[f"train/imitation_weight/{z}"] = float(weights[z])
            metrics[f"train/ess/{z}"] = float(ess[z])
        metrics["train/ratio_l1_pairwise"] = dice.pairwise_l1(used, self.log_count)
        metrics["train/skill_accuracy"] = self.skill_accuracy()
        metrics["train/expert_accuracy"] = self.expert_accuracy
        metrics["train/recent_loss"] = float(np.mean(self._recent)) if self._recent else math.nan
        return metrics

    @torch.no_grad()
    def skill_accuracy(self, rows: Tensor | None = None) -> float:
        """P(argmax q(.|s) = z) for s ~ d_z restricted to ``rows`` (default: the held-out
        episodes), averaged over z: sum_z 1/|Z| sum_H eta_z 1(guess = z) / sum_H eta_z.
        1/|Z| is chance; 1 means the skills are told apart on rows q never trained on."""
        if not self.algorithm.doi_loop:
            return math.nan
        rows = self.skill_holdout_rows if rows is None else rows
        if len(rows) == 0:
            return math.nan
        guess = torch.cat(
            [torch.logsumexp(heads, dim=0).argmax(dim=-1) for heads in self.skill_log_probs(rows)]
        )  # [H]
        hit = F.one_hot(guess, self.config.skills).T.float()  # [Z, H]
        eta = self.weight_log_ratios(self.log_eta[:, rows]).exp()  # [Z, H]
        return float(((eta * hit).sum(dim=1) / eta.sum(dim=1).clamp_min(1e-30)).mean())

    # -- policies ----------------------------------------------------------------------------
    def _policy_step(self) -> float:
        z = self.config.skills
        idx = self._indices(z, self.n)  # [Z, B]
        if self.policy_episode is None:
            log_w = self.weight_log_ratios(torch.gather(self.log_eta, 1, idx))
        else:
            if self._episode_log_weights is None:
                self._episode_log_weights = self.episode_log_weights()
            log_w = torch.gather(self._episode_log_weights, 1, idx)
        weights = log_w.exp()  # [Z, B]
        if self.policy_skipped is not None:
            weights = weights.masked_fill(self.policy_skipped[idx], 0.0)
        log_prob = self.policies.log_prob(self.policy_inputs(idx), self.unit_actions.gather(idx))
        loss = -(weights * log_prob).mean(dim=1).sum()
        self._apply("policies", loss)
        return float(loss.detach()) / z

    @torch.no_grad()
    def episode_log_weights(self) -> Tensor:
        """[Z, N]: every offline row's BC log-weight, the log of its skill's mean weight
        (the clipped ratios, as BC uses them) over the row's episode
        (``policy_episode_weights``). Each episode keeps the total weight the ratios give it,
        spread evenly over its rows. Holds one more [Z, N] tensor through the policy phase."""
        assert self.policy_episode is not None
        log_w = self.weight_log_ratios(self.log_eta[:, : self.n])  # [Z, N]
        top = log_w.max(dim=1, keepdim=True).values  # no overflow in exp
        episode = self.policy_episode
        count = int(episode.max()) + 1
        sums = torch.zeros(log_w.shape[0], count, dtype=log_w.dtype)
        sums.index_add_(1, episode, (log_w - top).exp())
        rows = torch.bincount(episode, minlength=count).to(log_w.dtype)
        return ((sums / rows).log() + top)[:, episode]

    def _apply(self, name: str, loss: Tensor, lr_scale: float = 1.0) -> None:
        optimizer = self.optimizers[name]
        for group in optimizer.param_groups:
            group["lr"] = self.config.lr * lr_scale
        optimizer.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        optimizer.step()

    # -- state -------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "modules": {k: m.state_dict() for k, m in self.modules.items()},
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
            "generator": self.generator.get_state(),
            "mu": self.mu,
            "mu_integral": self.mu_integral,
            "last_error": self.last_error,
            "mu_scale": self.mu_scale,
            "reward_expert": self.reward_expert,
            "log_eta_expert": self.log_eta_expert,
            "log_eta": self.log_eta,
            "ratio_weights": self.ratio_weights,
            "phase": self.phase,
            "step": self.step,
            "iteration": self.iteration,
            "expert_accuracy": self.expert_accuracy,
            "history": self.history,
            "recent": self._recent,
            "skill_labels": self.skill_labels,
            "policy_snapshots": self.policy_snapshots,
            "feasible_log_eta": self.feasible_log_eta,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s output. The position is checked first: an unknown
        phase would otherwise make :meth:`run` loop forever without a step; a tampered
        tensor raises ``RuntimeError``/``KeyError``/``TypeError`` (the caller names the file)."""
        phase, step, iteration = state["phase"], state["step"], state["iteration"]
        if phase not in (*self.algorithm.phases, "done"):
            raise ValueError(f"phase {phase!r:.40} is not one of {self.config.algorithm}'s: "
                             f"{', '.join(self.algorithm.phases)}, done")
        for name, value in (("step", step), ("iteration", iteration)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} is {value!r:.40}, expected a count")
        for k, m in self.modules.items():
            m.load_state_dict(state["modules"][k])
        for k, o in self.optimizers.items():
            o.load_state_dict(state["optimizers"][k])
        self.generator.set_state(state["generator"])
        self.mu = state["mu"]
        self.mu_integral = state["mu_integral"]
        self.last_error = state["last_error"]
        self.mu_scale = state.get("mu_scale", torch.ones_like(self.mu))
        self.reward_expert = state["reward_expert"]
        self.log_eta_expert = state["log_eta_expert"]
        self.log_eta = state["log_eta"]
        self.ratio_weights = state["ratio_weights"]
        self.phase, self.step, self.iteration = state["phase"], state["step"], state["iteration"]
        self.expert_accuracy = state["expert_accuracy"]
        self.history = list(state["history"])
        self._recent = list(state["recent"])
        self.skill_labels = state["skill_labels"]
        self.policy_snapshots = dict(state.get("policy_snapshots", {}))
        self.feasible_log_eta = state.get("feasible_log_eta")
        self._reward = None
        self._episode_log_weights = None


@torch.no_grad()
def absorbing_count(episode_ids: Any, terminals: Any) -> int:
    """How many self-loops of the absorbing state the data stands for: every episode that
    ends in a terminal, padded to the length of the longest episode (at least one each);
    0 when nothing terminates."""
    ids = np.asarray(episode_ids)
    ends = np.flatnonzero(np.asarray(terminals))
    if len(ends) == 0:
        return 0
    episodes, lengths = np.unique(ids, return_counts=True)
    length_of = dict(zip(episodes.tolist(), lengths.tolist()))
    return int(sum(max(1, int(lengths.max()) - length_of[int(ids[row])]) for row in ends))


def holdout_split(episode_ids: Any, share: float, seed: int) -> tuple[Tensor, Tensor]:
    """Row indices of the fitting and the held-out episodes ([N_fit], [N_held]): a seeded
    ``share`` of the episodes (at least one, none when there is only one episode)."""
    ids = torch.from_numpy(np.asarray(episode_ids))  # [N]
    unique = torch.unique(ids)
    held_count = 0 if len(unique) < 2 else max(1, round(share * len(unique)))
    order = torch.randperm(len(unique), generator=torch.Generator().manual_seed(seed + 2))
    held = torch.isin(ids, unique[order[:held_count]])
    return torch.nonzero(~held)[:, 0], torch.nonzero(held)[:, 0]


def kmeans_labels(
    x: Tensor | Rows,
    k: int,
    generator: torch.Generator,
    weights: Tensor,
    rows: Tensor | None = None,
    iterations: int = 30,
    sample: int = 4096,
    chunk: int = 16384,
) -> Tensor:
    """Lloyd's k-means (k-means++ seeding) on points drawn with probability ``weights`` from
    ``rows`` (default all; weights are per entry of ``rows``), so the partition is one of the
    expert-like data; every row of ``x`` then gets its nearest centre. [N]."""
    population = torch.arange(len(x)) if rows is None else rows
    pick = torch.multinomial(
        weights / weights.sum(), min(sample, len(population)), replacement=True,
        generator=generator,
    )
    pts = x.gather(population[pick]) if isinstance(x, Rows) else x[population[pick]]  # [S, Dv]
    centers = [pts[int(torch.randint(len(pts), (1,), generator=generator))]]
    for _ in range(1, k):
        d2 = torch.cdist(pts, torch.stack(centers)).min(dim=1).values.pow(2)
        centers.append(pts[int(torch.multinomial(d2 / d2.sum(), 1, generator=generator))])
    c = torch.stack(centers)  # [k, Dv]
    for _ in range(iterations):
        labels = torch.cdist(pts, c).argmin(dim=1)
        for j in range(k):
            members = pts[labels == j]
            if len(members):
                c[j] = members.mean(dim=0)
    return torch.cat([torch.cdist(part, c).argmin(dim=1) for part in in_chunks(x, chunk)])
