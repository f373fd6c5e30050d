"""``sweep.html``: one self-contained page (the plot inlined): the trials' table, the
diversity-imitation trade-off over epsilon with the seeds' spread as error bars, and the
recommended epsilon with its rule. Every string that comes from a run or the command line
is escaped."""

from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path
from typing import Any

from npcskills.evaluate.pictures import colors, figure
from npcskills.evaluate.report import _STYLE, _num, _table
from npcskills.fileio import atomic_write_text
from npcskills.sweep.results import PAGE_FILE, keeps_the_task, series_key

# (label, how to read it from a trial's figures); None where it does not apply
PANELS: list[tuple[str, Any]] = [
    ("offline: mean pairwise ratio L1 (diversity)", lambda f: f.get("ratio_l1_pairwise")),
    ("offline: KL estimate, max over skills", lambda f: f.get("kl_max")),
    ("rollouts: successor-feature spread", lambda f: (f.get("eval") or {}).get("sf_spread")),
    ("rollouts: skill identifiability", lambda f: (f.get("eval") or {}).get("identifiability")),
    (
        "rollouts: worst skill's task metric / expert's",
        lambda f: (f.get("eval") or {}).get("worst_relative_to_expert"),
    ),
    ("rollouts: falls (all skills)", lambda f: sum(f["eval"]["falls"]) if f.get("eval") else None),
]


def _tradeoff_png(content: dict[str, Any]) -> bytes | None:
    """The panels over epsilon: per series, the mean over seeds, bars from min to max."""
    done = [t for t in content["trials"] if t["status"] == "completed" and t["figures"]]
    if not done:
        return None
    panels = [(label, get) for label, get in PANELS if any(get(t["figures"]) is not None
                                                           for t in done)]
    cols = 3
    rows = math.ceil(len(panels) / cols)
    fig, axes = figure(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    keys = sorted({series_key(t) for t in done})
    palette = colors(len(keys))
    positive = all(float(t["epsilon"]) > 0 for t in done)
    ticks = sorted({float(t["epsilon"]) for t in done})
    for ax, (label, get) in zip(axes.flat, panels):
        for key, color in zip(keys, palette):
            by_eps: dict[float, list[float]] = {}
            for t in done:
                value = get(t["figures"])
                if series_key(t) == key and value is not None:
                    by_eps.setdefault(float(t["epsilon"]), []).append(float(value))
            if not by_eps:
                continue
            xs = sorted(by_eps)
            mean = [sum(by_eps[x]) / len(by_eps[x]) for x in xs]
            low = [m - min(by_eps[x]) for m, x in zip(mean, xs)]
            high = [max(by_eps[x]) - m for m, x in zip(mean, xs)]
            ax.errorbar(xs, mean, yerr=[low, high], marker="o", capsize=4, color=color,
                        label=key or None)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("epsilon")
        if positive:
            ax.set_xscale("log")
            ax.minorticks_off()
        ax.set_xticks(ticks, [f"{x:g}" for x in ticks])
        ax.grid(alpha=0.3)
        if "task metric" in label:
            ax.axhline(0.8, color="#b00", ls="--", lw=1)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    if any(keys):
        axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    return buffer.getvalue()


def _rows(content: dict[str, Any]) -> list[list[str]]:
    out = []
    for t in content["trials"]:
        f = t["figures"] or {}
        ev = f.get("eval") or {}
        keeps = keeps_the_task(f) if f else None
        out.append(
            [
                t["name"],
                t["status"],
                _eps(t["epsilon"]),
                str(t["grid"].get("seed", "")),
                _num(f.get("ratio_l1_pairwise")),
                _num(f.get("kl_max")),
                _num(ev.get("sf_spread")),
                _num(ev.get("identifiability")),
                _num(ev.get("worst_task_metric")),
                _num(ev.get("expert_task_metric")),
                str(sum(ev["falls"])) if ev else "n/a",
                "n/a" if keeps is None else ("yes" if keeps else "no"),
            ]
        )
    return out


def _eps(value: Any) -> str:
    return f"{value:g}" if isinstance(value, (int, float)) else str(value)


HEAD = [
    "trial", "status", "epsilon", "seed", "ratio L1", "KL max", "SF spread", "identifiability",
    "worst skill task", "expert task", "falls", "keeps the task",
]


def build_page(content: dict[str, Any]) -> str:
    esc = html.escape
    png = _tradeoff_png(content)
    plot = (
        f'<figure><img alt="trade-off over epsilon" src="data:image/png;base64,'
        f'{base64.b64encode(png).decode("ascii")}"><figcaption>Mean over seeds; the bars '
        "run from the lowest to the highest seed. Dashed: 0.8 x the expert.</figcaption></figure>"
        if png
        else "<p>No trial has completed yet: nothing to plot.</p>"
    )
    verdicts = []
    for key, s in content["series"].items():
        rec = s["recommended_epsilon"]
        who = f" ({esc(key)})" if key else ""
        verdicts.append(
            f"<li>recommended epsilon{who}: <b>{'none qualifies' if rec is None else f'{rec:g}'}"
            "</b>; " + ", ".join(
                f"{q['epsilon']:g} {'qualifies' if q['qualifies'] else 'does not'}"
                for q in s["qualifies"]
            ) + "</li>"
        )
    failed = [t for t in content["trials"] if t.get("error")]
    errors = (
        "<ul>" + "".join(f"<li>{esc(t['name'])} failed: {esc(t['error'])}</li>" for t in failed)
        + "</ul>" if failed else ""
    )
    counts = content["counts"]
    plan = content["plan"]
    seeds = ", ".join(map(str, plan["seeds"]))
    overrides = f" with --set {esc(' '.join(plan['set']))}" if plan["set"] else ""
    grid = "; ".join(f"{k} = {', '.join(v)}" for k, v in plan["grid"].items()) or "no grid"
    return f"""<!doctype html>
<html><head><meta charset="utf-8">
<title>npcskills sweep: {esc(Path(content["sweep_dir"]).name)}</title>
<style>{_STYLE}</style></head><body>
<h1>Sweep {esc(Path(content["sweep_dir"]).name)}</h1>
<p class="sub">{esc(plan["config"])}{overrides}: {esc(grid)}; seeds {esc(seeds)};
{counts["completed"]} completed, {counts["failed"]} failed, {counts["not run"]} not run;
eval {plan["eval_episodes"]} episodes per skill; each trial's run directory is
runs/&lt;trial&gt;/</p>
<section id="recommendation"><h2>Recommended epsilon</h2><ul>{"".join(verdicts)}</ul>
<p>Rule: {esc(content["rule"])}.</p></section>
<section id="tradeoff"><h2>Diversity against imitation, over epsilon</h2>{plot}</section>
<section id="trials"><h2>Trials</h2>{_table(HEAD, _rows(content))}{errors}</section>
</body></html>
"""


def write_page(sweep_dir: Path, content: dict[str, Any]) -> Path:
    path = sweep_dir / PAGE_FILE
    atomic_write_text(path, build_page(content))
    return path
