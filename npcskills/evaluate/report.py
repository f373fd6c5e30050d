"""``npcskills report``: one self-contained HTML page per run (images embedded, no network)."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

from npcskills import rundir
from npcskills.errors import UserError
from npcskills.fileio import atomic_write_text

SECTIONS = ("config", "skills", "gifs", "plots")
_MIME = {".gif": "image/gif", ".png": "image/png"}
_CAPTIONS = {
    "trajectories.png": "Paths of every skill (expert traces in grey)",
    "trajectories_blocked.png": "Paths with a blocker on the straight line",
    "style_series.png": "Style features over time",
    "training_curves.png": "Training: KL estimates, imitation weights, discriminator accuracy",
    "ratio_split.png": "How the skills' ratios split the offline data",
}
_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2rem auto; max-width: 1100px; color: #222; }
h1 { margin-bottom: 0; } .sub { color: #666; margin-top: .2rem; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 14px; }
td, th { border: 1px solid #ccc; padding: 4px 8px; text-align: right; }
th { background: #f3f3f3; } td:first-child, th:first-child { text-align: left; }
figure { display: inline-block; margin: .5rem; vertical-align: top; }
figcaption { font-size: 13px; color: #555; } img { max-width: 100%; border: 1px solid #ddd; }
pre { background: #f7f7f7; padding: .8rem; overflow-x: auto; font-size: 12px; }
"""


def _image(path: Path, caption: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (
        f'<figure><img alt="{html.escape(caption)}" src="data:{_MIME[path.suffix]};base64,'
        f'{data}"><figcaption>{html.escape(caption)}</figcaption></figure>'
    )


def _table(head: list[str], rows: list[list[str]]) -> str:
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    out += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows]
    return "".join(out) + "</table>"


def _num(value: Any, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def _failure_section(diagnostics: Any) -> str:
    """Weight shares around the terminals, and the warnings (summary.json's figures)."""
    if not isinstance(diagnostics, dict) or not diagnostics.get("uniform"):
        return ""
    k = diagnostics["k"]
    kinds = (("falling_episodes", "episodes that end in a terminal"),
             ("pre_terminal_rows", f"last {k} rows before a terminal"))
    who = [("uniform", diagnostics["uniform"])]
    who += [(f"expert {i}" if len(diagnostics["expert"]) > 1 else "expert", e)
            for i, e in enumerate(diagnostics["expert"])]
    who += [(f"skill {z}", f) for z, f in enumerate(diagnostics.get("skills") or [])]
    rows = [[label, *(f"{100 * float(figures[key]):.1f}%" for _, figures in who)]
            for key, label in kinds]
    warnings = "".join(f"<li>{html.escape(str(w))}</li>" for w in diagnostics.get("warnings", []))
    return (
        '<section id="failure"><h2>Weight on failure</h2>'
        + _table(["share of the weight on", *(w for w, _ in who)], rows)
        + (f"<ul>{warnings}</ul>" if warnings else "<p>No warnings.</p>")
        + "</section>"
    )


def build(run_dir: Path) -> str:
    summary = rundir.read_summary(run_dir)
    config = rundir.read_config_text(run_dir)
    eval_path = run_dir / rundir.EVAL_DIR / "eval.json"
    if not eval_path.is_file():
        raise UserError(f"{run_dir}: no evaluation yet; run npcskills eval {run_dir} first")
    try:
        result = json.loads(eval_path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise UserError(f"{eval_path}: not valid JSON ({exc})") from None
    style = sorted(result["skills"][0]["style"]) if result["skills"] else []
    rows = []
    for z, skill in enumerate(result["skills"]):
        rows.append(
            [
                str(z),
                _num(summary["kl_estimates"][z]),
                _num(summary["imitation_weights"][z], 2),
                f"{skill['task_metric']:.2f} ± {skill['task_metric_std']:.2f}",
                _num(skill["imitation_divergence"], 2),
                *(_num(skill["style"][f]) for f in style),
            ]
        )
    expert = result["expert"]
    sf = result["successor_feature_distance"]
    facts = [
        f"expert traces' task metric: {_num(expert['task_metric'])}; divergence floor "
        f"(expert half against half): {_num(expert['imitation_divergence_floor'], 2)}",
        f"successor-feature distance: mean pairwise {sf['mean_pairwise']:.3f}, "
        f"minimum {sf['min_pairwise']:.3f}",
        f"ratio L1 pairwise (offline): {summary['ratio_l1_pairwise']:.3f}",
    ]
    if "blocked" in result:
        facts.append(
            f"blocked runner: any-skill success {result['blocked']['any_skill_success']:.2f}"
        )
    if "baseline" in result:
        b = result["baseline"]
        facts.append(
            f"baseline {b['algorithm']} ({b.get('run_id')}): successor-feature distance "
            f"{b['successor_feature_distance']['mean_pairwise']:.3f}"
        )
    met = summary.get("constraints_met")
    if met is not None:
        facts.append(
            "KL constraints met (unclipped KL <= 1.1 epsilon for every skill)" if met else
            "KL constraints NOT met for skills "
            + ", ".join(str(z) for z, ok in enumerate(summary["kl_within_eps"]) if not ok)
        )
    if result.get("skill_identifiability") is not None:
        facts.append(f"skill identifiability in rollouts: {result['skill_identifiability']:.2f}"
                     f" (chance {1 / len(result['skills']):.2f})")
    failure_html = _failure_section(summary.get("terminal_diagnostics"))
    pictures = result.get("pictures", [])
    gifs = [p for p in pictures if p.endswith(".gif")]
    plots = [p for p in pictures if p.endswith(".png")]
    missing = [p for p in pictures if not (run_dir / "eval" / p).is_file()]
    if missing:
        raise UserError(f"{run_dir / 'eval'}: {missing[0]} is listed in eval.json but missing")
    gif_html = "".join(
        _image(run_dir / "eval" / g, g.replace(".gif", "").replace("_", " "))
        for g in (["skills.gif"] if "skills.gif" in gifs else [])
        + [g for g in gifs if g != "skills.gif"]
    )
    plot_html = "".join(_image(run_dir / "eval" / p, _CAPTIONS.get(p, p)) for p in plots)
    head = ["skill", "KL", "weight", "task", "imitation div.", *style]
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<title>npcskills report: {html.escape(run_dir.name)}</title>
<style>{_STYLE}</style></head><body>
<h1>{html.escape(run_dir.name)}</h1>
<p class="sub">{html.escape(summary["algorithm"])} on {html.escape(str(summary["env"]))}:
{summary["skills"]} skills, epsilon {summary["epsilon"]:g};
evaluated over {result["episodes"]} episodes (seed {result["seed"]})</p>
<section id="config"><h2>Config</h2><pre>{html.escape(config)}</pre></section>
<section id="skills"><h2>Skills</h2>{_table(head, rows)}
<ul>{"".join(f"<li>{html.escape(f)}</li>" for f in facts)}</ul></section>
{failure_html}
<section id="gifs"><h2>Every skill in motion</h2>{gif_html}</section>
<section id="plots"><h2>Plots</h2>{plot_html}</section>
</body></html>
"""


def write_report(run_dir: Path) -> Path:
    page = build(run_dir)
    path = run_dir / "report.html"
    atomic_write_text(path, page)
    return path
