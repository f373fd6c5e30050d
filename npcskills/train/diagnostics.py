"""Does the weighting reward failure? Label-free diagnostics around the dataset's terminals.

A terminal ends an episode in failure (a fall). Two things go wrong when the expert features
cannot see a failure (docs/method.md, "Terminals"):

- the ratios pile weight on the episodes that end in a terminal and on the rows just before
  it; the shares below compare the weight those rows get with their share of the rows;
- the state discriminator rates the rows just before a terminal as expert-like as the
  expert's own states; the features that would tell them apart are ranked.

Nothing here reads the per-episode behaviour labels: only ``terminals`` and episode ids.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

PRE_TERMINAL_ROWS = 10
"""k: the last k rows of an episode that ends in a terminal, the terminal row included."""
SHARE_WARNING = 2.0
"""A weight share above this multiple of the uniform share gets a warning line."""
TOP_FEATURES = 5


def terminal_episode_rows(episode_ids: NDArray[Any], terminals: NDArray[Any]) -> NDArray[np.bool_]:
    """(N,) the rows of every episode that ends in a terminal."""
    ids = np.asarray(episode_ids)
    out: NDArray[np.bool_] = np.isin(ids, ids[np.asarray(terminals, dtype=bool)])
    return out


@dataclass(frozen=True)
class TerminalRows:
    """Masks over the N offline rows."""

    falling: NDArray[np.bool_]  # (N,) rows of an episode that ends in a terminal
    pre_terminal: NDArray[np.bool_]  # (N,) the last k rows of such an episode

    @classmethod
    def of(cls, episode_ids: NDArray[Any], terminals: NDArray[Any], k: int) -> TerminalRows:
        ids = np.asarray(episode_ids)
        ends = np.flatnonzero(np.asarray(terminals))
        falling = terminal_episode_rows(ids, terminals)
        pre = np.zeros(len(ids), dtype=bool)
        for end in ends:
            start = end
            while start > 0 and end - start + 1 < k and ids[start - 1] == ids[end]:
                start -= 1
            pre[start : end + 1] = True
        return cls(falling, pre)


def shares(weights: NDArray[np.floating[Any]], rows: TerminalRows) -> dict[str, float]:
    """The share of ``weights`` (N,) that falls on each kind of row."""
    total = float(weights.sum())
    if total <= 0:
        return {"falling_episodes": float("nan"), "pre_terminal_rows": float("nan")}
    return {
        "falling_episodes": float(weights[rows.falling].sum() / total),
        "pre_terminal_rows": float(weights[rows.pre_terminal].sum() / total),
    }


def separating_features(
    names: tuple[str, ...],
    pre_terminal: NDArray[np.floating[Any]],
    expert: NDArray[np.floating[Any]],
) -> list[dict[str, Any]]:
    """Features ranked by how well they tell the rows before a terminal from the expert's
    states: |standardised mean difference| (Cohen's d with the pooled std), best first."""
    out = []
    for j, name in enumerate(names):
        a, b = pre_terminal[:, j].astype(np.float64), expert[:, j].astype(np.float64)
        pooled = np.sqrt((a.var() + b.var()) / 2)
        d = abs(a.mean() - b.mean()) / pooled if pooled > 0 else (
            0.0 if a.mean() == b.mean() else float("inf")
        )
        out.append({"feature": name, "separation": float(d)})
    return sorted(out, key=lambda r: -r["separation"])


def terminal_diagnostics(
    *,
    episode_ids: NDArray[Any],
    terminals: NDArray[Any],
    observations: NDArray[np.float32],
    observation_names: tuple[str, ...],
    trace_states: NDArray[np.float32],
    trace_names: tuple[str, ...],
    expert_features: tuple[str, ...],
    log_eta_expert: NDArray[np.float32],
    log_eta: NDArray[np.float32],
    reward_rows: NDArray[np.float32],
    reward_expert_states: NDArray[np.float32],
    skills_have_own_ratios: bool,
) -> dict[str, Any]:
    """The figures and warnings; ``None`` entries where the data has no terminal.

    Shapes: ``log_eta_expert`` (M, N), ``log_eta`` (Z, N) over the offline rows,
    ``reward_rows`` (N,) R_E of the offline rows and ``reward_expert_states`` (T,) of the
    traces (member 0).
    """
    k = PRE_TERMINAL_ROWS
    rows = TerminalRows.of(episode_ids, terminals, k)
    n = len(rows.falling)
    result: dict[str, Any] = {"k": k, "terminal_rows": int(np.asarray(terminals).sum())}
    if result["terminal_rows"] == 0:
        result.update(uniform=None, expert=None, skills=None, discriminator=None, warnings=[])
        return result
    uniform = shares(np.ones(n), rows)
    expert = [shares(np.exp(m.astype(np.float64)), rows) for m in log_eta_expert]
    skills = (
        [shares(np.exp(s.astype(np.float64)), rows) for s in log_eta]
        if skills_have_own_ratios
        else None
    )
    warnings = _share_warnings(uniform, expert, skills, k)
    discriminator = _discriminator_check(
        rows.pre_terminal, observations, observation_names, trace_states, trace_names,
        reward_rows, reward_expert_states,
    )
    if not discriminator["sees_failure"]:
        warnings.append(_blind_discriminator_warning(discriminator, expert_features, k))
    result.update(
        uniform=uniform,
        expert=expert,
        skills=skills,
        discriminator=discriminator,
        warnings=warnings,
    )
    return result


def _share_warnings(
    uniform: dict[str, float],
    expert: list[dict[str, float]],
    skills: list[dict[str, float]] | None,
    k: int,
) -> list[str]:
    """A line for each weight share over SHARE_WARNING times the rows' own share."""
    warnings = []
    for who, figures in [("expert ratios" + (f" (member {i})" if len(expert) > 1 else ""), f)
                         for i, f in enumerate(expert)] + [
                            (f"skill {z}", f) for z, f in enumerate(skills or [])]:
        for key, label in (("falling_episodes", "episodes that end in a terminal"),
                           ("pre_terminal_rows", f"the last {k} rows before a terminal")):
            if figures[key] > SHARE_WARNING * uniform[key]:
                warnings.append(
                    f"{who} put {figures[key]:.1%} of their weight on {label} "
                    f"({uniform[key]:.1%} of the rows): the weighting rewards failure"
                )
    return warnings


def _discriminator_check(
    pre_terminal: NDArray[np.bool_],
    observations: NDArray[np.float32],
    observation_names: tuple[str, ...],
    trace_states: NDArray[np.float32],
    trace_names: tuple[str, ...],
    reward_rows: NDArray[np.float32],
    reward_expert_states: NDArray[np.float32],
) -> dict[str, Any]:
    """Does R_E rate the rows before a terminal below the expert's states, and which of the
    features both files carry tell those rows from the traces best."""
    pre_reward = float(reward_rows[pre_terminal].mean())
    expert_reward = float(reward_expert_states.mean())
    usable = [name for name in trace_names if name in observation_names]
    cols = [observation_names.index(name) for name in usable]
    trace_cols = [trace_names.index(name) for name in usable]
    ranked = separating_features(
        tuple(usable), observations[pre_terminal][:, cols], trace_states[:, trace_cols]
    )[:TOP_FEATURES]
    return {
        "pre_terminal_reward": pre_reward,
        "expert_states_reward": expert_reward,
        "sees_failure": pre_reward < expert_reward,
        "separating_features": ranked,
    }


def _blind_discriminator_warning(
    discriminator: dict[str, Any], expert_features: tuple[str, ...], k: int
) -> str:
    pre_reward = discriminator["pre_terminal_reward"]
    expert_reward = discriminator["expert_states_reward"]
    best = ", ".join(
        f"{r['feature']} ({r['separation']:.1f})" for r in discriminator["separating_features"]
        if r["feature"] not in expert_features
    ) or "none beyond the expert features"
    return (
        f"the state discriminator rates the last {k} rows before a terminal as expert-like "
        f"as the expert's own states (mean R_E {pre_reward:+.2f} against "
        f"{expert_reward:+.2f}): "
        f"the expert features {list(expert_features)} cannot see the failure; features that "
        f"separate those rows from the traces (standardised difference): {best}"
    )
