"""What the networks and ratios say about the data: read, never trained.

The phases, the summary and ``npcskills validate`` read these figures off a
:class:`~npcskills.train.state.TrainerState` and the :class:`~npcskills.train.shaping.TrainingData`:
the state discriminator's logits, the skills' KL estimates, the weights the ratios give,
the skill discriminator's log-probabilities and accuracy. Every full-dataset pass goes in
chunks of ``chunk`` rows. Shapes as in :mod:`npcskills.train.shaping`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from npcskills.algorithms import Algorithm
from npcskills.train import dice
from npcskills.train.heap import release_free_memory
from npcskills.train.rows import Rows, in_chunks
from npcskills.train.shaping import TrainingData
from npcskills.train.state import TrainerState


@dataclass(frozen=True)
class Estimates:
    data: TrainingData
    algorithm: Algorithm
    skills: int
    chunk: int
    clip: float | None  # ratios.log_ratio_clip

    @torch.no_grad()
    def chunked(self, fn: Callable[[Tensor], Tensor], x: Tensor | Rows) -> Tensor:
        """fn over the rows of x in chunks, each written into one preallocated output along
        its last dim (a list of parts and a cat would hold the result twice), the heap's
        free pages given back after every chunk (heap.py)."""
        out: Tensor | None = None
        start = 0
        for part in in_chunks(x, self.chunk):
            y = fn(part)
            if out is None:
                out = torch.empty(*y.shape[:-1], len(x), dtype=y.dtype)
            out[..., start : start + y.shape[-1]] = y
            start += y.shape[-1]
            del y
            release_free_memory()
        assert out is not None and start == len(x)
        return out

    def weights(self, log_eta: Tensor) -> Tensor:
        """The log-weights that the skill discriminator, k-means and BC use: ``log_eta``
        clipped to [-c, c] after normalisation with ``ratios.log_ratio_clip`` c (so mean(eta)
        may leave 1; a weighted mean's optimum does not depend on the weights' scale), else
        ``log_eta`` itself. Rewards, KL estimates and constraints always use the unclipped
        ratios, so a clip cannot make a constraint look met."""
        return log_eta if self.clip is None else log_eta.clamp(-self.clip, self.clip)

    @staticmethod
    def disc_logits(state: TrainerState, x: Tensor) -> Tensor:
        """The state discriminator's logits: [B, E] or [M, B, E] -> [M, B]."""
        logits: Tensor = state.networks.state_disc(x)[..., 0]
        return logits

    @torch.no_grad()
    def expert_logits(self, state: TrainerState, states: Tensor) -> Tensor:
        """The state discriminator's logits [M, H] of normalised expert-feature states
        [H, E] that are not the absorbing state (the flag column added when the data has
        one): what ``npcskills validate`` scores held-out rows with."""
        if self.data.absorbing:
            states = torch.cat([states, torch.zeros(len(states), 1)], dim=1)
        return self.disc_logits(state, states)

    @torch.no_grad()
    def expert_state_rewards(self, state: TrainerState) -> Tensor:
        """R_E of the expert traces' states, [M, T]."""
        return self.chunked(lambda x: self.disc_logits(state, x), self.data.expert)

    @torch.no_grad()
    def kl(self, state: TrainerState) -> Tensor:
        """phi_z against the expert ratios; for smodice against the members' mean ratio."""
        log_eta = state.log_eta
        if self.algorithm.kl_reference == "members_mean":
            reference = torch.logsumexp(log_eta, dim=0) - math.log(len(log_eta))
        else:
            reference = state.log_eta_expert[0]
        return dice.kl_estimate(log_eta, reference, self.data.log_count)

    @torch.no_grad()
    def offline_kl_to_expert(self, state: TrainerState) -> float:
        """KL(d_O || d_E) estimated as uniform weights would score it: the mean of -log eta_E
        over the rows the data stands for (the absorbing row with its multiplicity, as every
        KL estimate here), averaged over the expert members. A plain mean over the rows
        ignored that multiplicity and went negative on data with terminals."""
        log_eta_e = state.log_eta_expert
        kl = dice.kl_estimate(torch.zeros_like(log_eta_e), log_eta_e, self.data.log_count)
        return float(kl.mean())

    @torch.no_grad()
    def skill_log_probs(self, state: TrainerState, rows: Tensor | None = None) -> Iterator[Tensor]:
        """log q(z | Pi_D(s)) of every head, [K, C, Z] per chunk of C offline rows (all of
        them in order, or ``rows``): never [K, N, Z] at once."""
        for x in self.data.skill_in.chunks(self.chunk, rows):
            yield F.log_softmax(state.networks.skill_disc(x), dim=-1)
            release_free_memory()  # the chunk's activations, freed: heap.py

    @torch.no_grad()
    def skill_accuracy(self, state: TrainerState, rows: Tensor | None = None) -> float:
        """P(argmax q(.|s) = z) for s ~ d_z restricted to ``rows`` (default: the held-out
        episodes), averaged over z: sum_z 1/|Z| sum_H eta_z 1(guess = z) / sum_H eta_z.
        1/|Z| is chance; 1 means the skills are told apart on rows q never trained on."""
        if not self.algorithm.doi_loop:
            return math.nan
        rows = self.data.holdout_rows if rows is None else rows
        if len(rows) == 0:
            return math.nan
        guess = torch.cat([torch.logsumexp(heads, dim=0).argmax(dim=-1)
                           for heads in self.skill_log_probs(state, rows)])  # [H]
        hit = F.one_hot(guess, self.skills).T.float()  # [Z, H]
        eta = self.weights(state.log_eta[:, rows]).exp()  # [Z, H]
        return float(((eta * hit).sum(dim=1) / eta.sum(dim=1).clamp_min(1e-30)).mean())
