"""What a finished run says: ``summary.json``'s figures, the ratios and the saved policies.

Every figure comes from the trainer's :class:`~npcskills.train.trainer.Outcome` and the
prepared data; nothing here trains or reads a policy's actions. :func:`skills_table` is the
table ``npcskills train`` prints at the end.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np
import torch

import npcskills
from npcskills import rundir
from npcskills.config.schema import CONSTRAINT_TOLERANCE, TrainConfig
from npcskills.fileio import file_sha256, finite_for_json
from npcskills.train import dice
from npcskills.train.data import PreparedData
from npcskills.train.diagnostics import terminal_diagnostics
from npcskills.train.extraction import kept_figures
from npcskills.train.mixed_play import mixed_play, splits
from npcskills.train.singling import Singling, indistinct, singling
from npcskills.train.trainer import Outcome
from npcskills.train.two_groups import UNLIKE_EXPERT_SD

COVERAGE_ACCURACY = 0.99
"""Expert-vs-offline accuracy at or above which the traces count as not covered."""


def inputs_of(data: PreparedData) -> dict[str, str]:
    """The files a run trains on and their sha256, as the checkpoint and summary keep them."""
    return {
        "dataset": str(data.dataset_path.resolve()),
        "dataset_sha256": data.data_sha256,
        "traces": str(data.traces_path.resolve()),
        "traces_sha256": file_sha256(data.traces_path),
    }


def build_summary(config: TrainConfig, data: PreparedData, out: Outcome,
                  run_id: str) -> dict[str, Any]:
    """Every figure of summary.json but the policy selection and the wall time, which the
    caller adds once the policies are final."""
    phi = [float(v) for v in out.kl]  # unclipped: the constraint as it stands
    within = constraint_check(config, phi, out.algorithm.doi_loop)
    n = out.n
    # the ratios as BC weighs them (clipped when log_ratio_clip is set), [Z, R]; with
    # extraction.leave_out BC leaves those rows out of these
    ess = dice.effective_sample_size(out.weights[:, :n])  # over the offline rows
    accuracy = out.expert_accuracy
    summary = {
        "status": "completed",
        "env": config.character or data.dataset.metadata.env,
        "algorithm": config.algorithm,
        "skills": config.skills,
        "epsilon": config.epsilon,
        "seed": config.seed,
        "kl_estimates": phi,
        "kl_within_eps": within,
        "constraints_met": None if within is None else all(within),
        "imitation_weights": [float(v) for v in out.imitation_weights],
        # the loop iteration whose ratios each skill's policy trained on: the last, or the
        # skill's last iterate within 1.1 epsilon when the last was above (docs/method.md)
        "ratio_iteration": out.ratio_iterations,
        "ratio_l1_pairwise": dice.pairwise_l1(out.weights, out.log_count),
        "effective_sample_size": [float(v) for v in ess],
        "discriminator": {
            "expert_vs_offline_accuracy": accuracy,
            "skill_accuracy": out.skill_accuracy,
            "skill_accuracy_fit_rows": out.skill_accuracy_fit,
        },
        **_means(config, data, out),
        "coverage_warning": bool(accuracy >= COVERAGE_ACCURACY),
        "singling": _singling(data, out.log_eta_expert[0, : out.n].numpy()),
        # the one-line warning when the expert features cannot tell the expert's play from
        # the rest (train/singling.py, indistinct); null when they can
        "expert_indistinct": indistinct(accuracy, out.offline_kl_to_expert,
                                        config.ratios.discriminator_steps),
        "terminal_diagnostics": _failure(data, out),
        "absorbing_rows": int(out.absorbing),
        # KL(d_O || d_E): what uniform weighting of the offline data would score, a reference
        # figure. An epsilon above it makes uniform weights feasible, which does not make the
        # constraint slack at the diversity optimum (docs/method.md, "Choosing epsilon").
        "offline_kl_to_expert": out.offline_kl_to_expert,
        "data": {
            **inputs_of(data),
            "transitions": data.dataset.size,
            "expert_states": int(len(data.traces.observations)),
        },
        "npcskills_version": npcskills.__version__,
        "run_id": run_id,
    }
    stopping = _stopping(config, out)
    if stopping is not None:
        summary["stopping"] = stopping
    if out.episode_mask is not None:  # what each skill cloned (extraction.focus); none: absent
        summary["focus"] = {"rule": config.focus_rule(),
                            **kept_figures(out.episode_mask, out.episode_mass)}
    finite: dict[str, Any] = finite_for_json(summary)
    return finite


def _stopping(config: TrainConfig, out: Outcome) -> dict[str, Any] | None:
    """Where the loop and behaviour cloning stopped, and by which rule (docs/training.md,
    "When training stops"); None when neither rule is on (runs from before them)."""
    loop, extraction = config.loop, config.extraction
    if not loop.settle_iterations and not extraction.patience:
        return None
    return {
        "loop": {"settle_iterations": loop.settle_iterations,
                 "stopped_at_iteration": out.stopped.get("loop"),
                 "of": loop.outer_iterations} if out.algorithm.doi_loop else None,
        "policy": {"patience": extraction.patience, "check_every": extraction.check_every,
                   "stopped_at_step": out.stopped.get("policy"), "of": extraction.steps,
                   "held_out_loss": out.held_out[-1] if out.held_out else None},
    }


def expert_singling(data: PreparedData, log_eta_expert: np.ndarray,
                    rows: np.ndarray | None = None) -> Singling | None:
    """How much the expert ratios [N] (of ``rows`` of the dataset, default all) favour the
    episodes that look most like the traces, by every trace feature (train/singling.py)."""
    ds, traces = data.dataset, data.traces
    names = list(ds.metadata.observation_names)
    features = tuple(f for f in traces.feature_names if f in names)
    observations, episode_ids = ds.observations, ds.episode_ids
    if rows is not None:
        observations, episode_ids = observations[rows], episode_ids[rows]
    return singling(observations, episode_ids, np.array([names.index(f) for f in features]),
                    data.obs_mean, data.obs_std, traces.columns(list(features)),
                    log_eta_expert, features)


def _singling(data: PreparedData, log_eta_expert: np.ndarray) -> dict[str, Any] | None:
    found = expert_singling(data, log_eta_expert)
    return None if found is None else asdict(found)


def _means(config: TrainConfig, data: PreparedData, out: Outcome) -> dict[str, Any]:
    """Each skill's weighted means of the diversity and the expert features (its style and
    its imitation), the expert traces' own means, and the means of the expert features over
    the episodes each skill's policy clones, with a warning line for each skill whose
    cloned episodes are far from the traces in them; and those episodes in two groups, with a
    warning line for each skill that clones two kinds of play (:func:`_mixed`)."""
    eta = out.weights[:, : out.n].exp().numpy()  # [Z, N], the offline rows
    eta /= eta.mean(axis=1, keepdims=True)  # in place: a second [Z, N] is 200 MB at 10M rows
    names, columns = data.expert_features, data.expert_columns
    means, episode_totals = column_passes(eta, data.dataset.observations, out.episode.numpy(),
                                          columns)  # [Z, D], [E, C]

    def named(z: int, names: Any, columns: Any) -> dict[str, float]:
        return {name: float(means[z, col]) for name, col in zip(names, columns)}

    expert = {name: float(v) for name, v in
              zip(names, data.traces.columns(list(names)).mean(axis=0))}
    cloned = cloned_episode_means(out, episode_totals)
    cloned_means = [dict(zip(names, (float(v) for v in row))) for row in cloned]
    spread = {name: float(data.obs_std[col]) for name, col in zip(names, columns)}
    return {
        "style": [named(z, data.diversity_features, data.diversity_columns)
                  for z in range(config.skills)],
        "expert_feature_means": [named(z, names, columns) for z in range(config.skills)],
        "expert_traces_means": expert,
        "cloned_expert_feature_means": cloned_means,
        "unlike_expert": unlike_expert(cloned_means, expert, spread, config.epsilon),
        **_mixed(data, out),
    }


def _mixed(data: PreparedData, out: Outcome) -> dict[str, Any]:
    """Each skill's cloned episodes in two groups (train/mixed_play.py), and a warning line
    for each skill that clones two kinds of play. Not judged when every skill weighs the
    offline rows uniformly (``bc``): that clones all the data by design."""
    if out.descriptors is None:
        return {"cloned_play_split": None, "mixed_play": []}
    found = splits(out.episode_mass, out.episode_mask, out.descriptors)
    episode = out.episode.numpy()
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    ids = np.asarray(data.dataset.episode_ids[starts])  # [E] each episode's id in the data
    return {
        "cloned_play_split": [None if f is None else {**asdict(f), "heaviest": [
            int(ids[e]) for e in f.heaviest]} for f in found],
        "mixed_play": mixed_play(found, ids),
    }


def cloned_episode_means(out: Outcome, episode_totals: np.ndarray) -> np.ndarray:
    """[Z, C] the columns of the episodes each skill clones (``out.episode_mask``; all
    without a focus), from their per-episode sums ``episode_totals`` [E, C]: every episode's
    own mean, weighted by its share of the skill's weight. Episode means, not the rows'
    weighted mean: which players' play a policy copies, not where within their episodes its
    ratios lean (the runner's lean towards the start, where goal_dx is large)."""
    size = np.bincount(out.episode.numpy(), minlength=len(episode_totals)).clip(min=1)
    own = episode_totals / size[:, None]
    mass = out.episode_mass.numpy()  # [Z, E]
    if out.episode_mask is not None:
        mass = mass * out.episode_mask.numpy()
    result: np.ndarray = (mass @ own) / np.maximum(mass.sum(axis=1), 1e-300)[:, None]
    return result


def unlike_expert(cloned: list[dict[str, float]], traces: dict[str, float],
                  spread: dict[str, float], epsilon: float) -> list[str]:
    """One warning line per skill whose cloned episodes' mean of some expert feature lies
    :data:`UNLIKE_EXPERT_SD` offline standard deviations (``spread``) or more from the
    traces' mean, naming the farthest feature and what to try."""
    lines = []
    for z, means in enumerate(cloned):
        off = {name: (means[name] - traces[name]) / spread[name] for name in traces}
        name = max(off, key=lambda f: abs(off[f]))
        if abs(off[name]) >= UNLIKE_EXPERT_SD:
            lines.append(
                f"skill {z} clones play unlike the expert's: its episodes' {name} averages "
                f"{means[name]:.3g} against the traces' {traces[name]:.3g}, "
                f"{abs(off[name]):.2f} standard deviations of the offline data away (warned "
                f"from {UNLIKE_EXPERT_SD:g}) at epsilon {epsilon:g}, so its policy is unlikely "
                "to do what the expert does; try richer features.expert or more expert-like "
                "episodes in the data")
    return lines


@torch.no_grad()
def _failure(data: PreparedData, out: Outcome) -> dict[str, Any]:
    """The label-free weight-on-failure diagnostics (npcskills/train/diagnostics.py)."""
    n, ds = out.n, data.dataset
    return terminal_diagnostics(
        episode_ids=ds.episode_ids,
        terminals=ds.terminals,
        observations=ds.observations,
        observation_names=tuple(ds.metadata.observation_names),
        trace_states=data.traces.observations,
        trace_names=tuple(data.traces.feature_names),
        expert_features=tuple(data.expert_features),
        log_eta_expert=out.log_eta_expert[:, :n].numpy(),
        log_eta=out.weights[:, :n].numpy(),
        reward_rows=out.reward_expert[0, :n].numpy(),
        reward_expert_states=out.expert_state_rewards[0].numpy(),
        skills_have_own_ratios=out.algorithm.skill_ratios != "uniform",
    )


def column_passes(
    eta: np.ndarray, raw: np.ndarray, episode: np.ndarray, columns: np.ndarray,
    chunk: int = 1 << 16,
) -> tuple[np.ndarray, np.ndarray]:
    """In one pass over ``raw`` (N, D) in row blocks, in float64 (a memory map is read once,
    in order, never whole): mean_N(eta_z * x[:, d]) for every skill and column, [Z, D], and
    every episode's sum of the ``columns`` (``episode`` [N], 0..E-1), [E, C]."""
    count = int(episode.max()) + 1
    total = np.zeros((eta.shape[0], raw.shape[1]))
    episode_totals = np.zeros((count, len(columns)))
    for start in range(0, len(raw), chunk):
        block = np.asarray(raw[start : start + chunk], dtype=np.float64)
        total += eta[:, start : start + chunk].astype(np.float64) @ block
        for j, col in enumerate(columns):
            episode_totals[:, j] += np.bincount(episode[start : start + chunk],
                                                weights=block[:, col], minlength=count)
    means: np.ndarray = total / len(raw)
    return means, episode_totals


def ratios_of(out: Outcome) -> rundir.Ratios:
    """The final log-ratios over the offline rows, and the absorbing state's apart."""
    n = out.n
    log_eta, log_eta_e = out.log_eta.numpy(), out.log_eta_expert.numpy()
    empty = np.zeros(0, np.float32)
    return rundir.Ratios(
        log_eta=log_eta[:, :n],
        log_eta_expert=log_eta_e[:, :n],
        log_eta_absorbing=log_eta[:, n:].reshape(-1) if out.absorbing else empty,
        log_eta_expert_absorbing=log_eta_e[:, n:].reshape(-1) if out.absorbing else empty,
        absorbing_count=int(out.absorbing),
        reward_expert=out.reward_expert[:, :n].numpy(),
    )


def constraint_check(config: TrainConfig, phi: list[float], loop: bool) -> list[bool] | None:
    """Per skill, unclipped phi_z <= CONSTRAINT_TOLERANCE * epsilon; None without a DOI loop
    (the baselines have no constraint)."""
    if not loop:
        return None
    return [v <= CONSTRAINT_TOLERANCE * config.epsilon for v in phi]


def saved_policies(config: TrainConfig, data: PreparedData, out: Outcome) -> rundir.SavedPolicies:
    """Everything an export needs, without the trainer: weights, normalisation, names,
    bounds, and the parity sample of offline observations."""
    meta = data.dataset.metadata
    rows, low, high = data.parity_inputs
    return rundir.SavedPolicies(
        skills=config.skills,
        hidden=tuple(config.policy_layers()),
        state_dict=out.policies.state_dict(),
        obs_mean=np.array(data.obs_mean, dtype=np.float32),
        obs_std=np.array(data.obs_std, dtype=np.float32),
        action_low=np.array(meta.action_low, dtype=np.float32),
        action_high=np.array(meta.action_high, dtype=np.float32),
        observation_names=tuple(meta.observation_names),
        action_names=tuple(meta.action_names),
        control_dt=float(meta.control_dt),
        env=config.character or meta.env,
        env_id=meta.extra.get("env_id"),
        algorithm=config.algorithm,
        epsilon=config.epsilon,
        kl_estimates=tuple(float(v) for v in out.kl),
        data_sha256=data.data_sha256,
        parity_observations=rows,
        data_low=low,
        data_high=high,
        policy_features=tuple(data.policy_features),
        history=data.history,
    )


def skills_table(summary: dict[str, Any]) -> str:
    """The closing table: one row per skill, KL, imitation weight, ESS and style means."""
    features = list(summary["style"][0]) if summary["style"] else []
    shown = features[:6]
    head = ["skill", "KL", "weight", "ESS", *shown]
    rows = [head]
    for z in range(summary["skills"]):
        rows.append(
            [
                str(z),
                f"{summary['kl_estimates'][z]:.3f}",
                f"{summary['imitation_weights'][z]:.2f}",
                f"{summary['effective_sample_size'][z]:.0f}",
                *(f"{summary['style'][z][f]:.3f}" for f in shown),
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    extra = (
        f" (+{len(features) - len(shown)} more style features in summary.json)"
        if len(features) > len(shown)
        else ""
    )
    return "\n".join(lines) + extra
