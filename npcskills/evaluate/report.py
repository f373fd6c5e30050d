"""``npcskills report``: one self-contained HTML page per run (images embedded, no network).

The page leads with the skills: the table and the GIFs (the side-by-side ``skills.gif`` at
its own size, so each 320 px panel shows the gait), then the weight-on-failure figures and
the plots; the config comes last, folded away in a ``<details>``."""

from __future__ import annotations

import base64
import html
import json
import os
from pathlib import Path
from typing import Any

from npcskills import rundir
from npcskills.errors import UserError
from npcskills.fileio import atomic_write_text, inside, not_a_file
from npcskills.untrusted import read_bytes, read_json

SECTIONS = ("skills", "gifs", "plots", "config")
"""The page's sections in page order (``failure`` sits before the plots when present)."""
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
figure.wide { display: block; overflow-x: auto; } figure.wide img { max-width: none; }
details summary { cursor: pointer; }
pre { background: #f7f7f7; padding: .8rem; overflow-x: auto; font-size: 12px; }
"""


def _image(path: Path, caption: str, wide: bool = False) -> str:
    """``wide``: shown at its own size (scrolling sideways if need be), never shrunk."""
    data = base64.b64encode(read_bytes(path)).decode("ascii")  # a regular file, bounded
    figure = '<figure class="wide">' if wide else "<figure>"
    return (
        f'{figure}<img alt="{html.escape(caption)}" '
        f'src="data:{_MIME[path.suffix]};base64,'
        f'{data}"><figcaption>{html.escape(caption)}</figcaption></figure>'
    )


def _table(head: list[str], rows: list[list[str]]) -> str:
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    out += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows]
    return "".join(out) + "</table>"


def _num(value: float | None, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


class _Record:
    """A JSON object from a run file whose every field is type-checked where it is read, so
    a tampered ``summary.json`` or ``eval.json`` is one line naming the file and the field,
    and only checked numbers (or escaped text) reach the page."""

    def __init__(self, where: str, data: Any) -> None:
        if not isinstance(data, dict):
            raise UserError(f"{where}: expected a JSON object, got {type(data).__name__}")
        self.where, self.data = where, data

    def has(self, key: str) -> bool:
        return key in self.data

    def _get(self, key: str, kinds: tuple[type, ...], expected: str, optional: bool) -> Any:
        if key not in self.data:
            raise UserError(f"{self.where}: '{key}' is missing")
        value = self.data[key]
        if value is None and optional:
            return None
        if isinstance(value, bool) and bool not in kinds or not isinstance(value, kinds):
            raise UserError(f"{self.where}: '{key}' is {json.dumps(value)[:80]}, expected "
                            f"{expected}")
        return value

    def number(self, key: str) -> float:
        return float(self._get(key, (int, float), "a number", False))

    def number_or_none(self, key: str) -> float | None:
        value = self._get(key, (int, float), "a number or null", True)
        return None if value is None else float(value)

    def integer(self, key: str) -> int:
        return int(self._get(key, (int,), "an integer", False))

    def text(self, key: str) -> str:
        return str(self._get(key, (str,), "text", False))

    def text_or_none(self, key: str) -> str | None:
        value = self._get(key, (str,), "text or null", True)
        return None if value is None else str(value)

    def flag_or_none(self, key: str) -> bool | None:
        value = self._get(key, (bool,), "true, false or null", True)
        return None if value is None else bool(value)

    def record(self, key: str) -> _Record:
        return _Record(f"{self.where} '{key}'", self._get(key, (dict,), "an object", False))

    def records(self, key: str) -> list[_Record]:
        items = self._get(key, (list,), "a list", False)
        return [_Record(f"{self.where} '{key}'[{i}]", v) for i, v in enumerate(items)]

    def items(self, key: str, kinds: tuple[type, ...], expected: str) -> list[Any]:
        items = self._get(key, (list,), f"a list of {expected}", False)
        for i, v in enumerate(items):
            if isinstance(v, bool) and bool not in kinds or not isinstance(v, kinds):
                raise UserError(f"{self.where}: '{key}'[{i}] is {json.dumps(v)[:80]}, expected "
                                f"{expected}")
        return list(items)

    def numbers_or_none(self, key: str) -> list[float | None]:
        values = self.items(key, (int, float, type(None)), "numbers or nulls")
        return [None if v is None else float(v) for v in values]

    def numbers_by_name(self, key: str) -> dict[str, float | None]:
        table = self.record(key)
        return {name: table.number_or_none(name) for name in table.data}


def _failure_section(summary: _Record) -> str:
    """Weight shares around the terminals, and the warnings (summary.json's figures)."""
    if not summary.has("terminal_diagnostics") or summary.data["terminal_diagnostics"] is None:
        return ""
    diagnostics = summary.record("terminal_diagnostics")
    if not diagnostics.data.get("uniform"):
        return ""
    k = diagnostics.integer("k")
    kinds = (("falling_episodes", "episodes that end in a terminal"),
             ("pre_terminal_rows", f"last {k} rows before a terminal"))
    experts = diagnostics.records("expert")
    who = [("uniform", diagnostics.record("uniform"))]
    who += [(f"expert {i}" if len(experts) > 1 else "expert", e) for i, e in enumerate(experts)]
    if diagnostics.has("skills") and diagnostics.data["skills"] is not None:
        who += [(f"skill {z}", f) for z, f in enumerate(diagnostics.records("skills"))]
    rows = [[label, *(f"{100 * figures.number(key):.1f}%" for _, figures in who)]
            for key, label in kinds]
    listed = diagnostics.items("warnings", (str,), "text") if diagnostics.has("warnings") else []
    warnings = "".join(f"<li>{html.escape(w)}</li>" for w in listed)
    return (
        '<section id="failure"><h2>Weight on failure</h2>'
        + _table(["share of the weight on", *(w for w, _ in who)], rows)
        + (f"<ul>{warnings}</ul>" if warnings else "<p>No warnings.</p>")
        + "</section>"
    )


def _pictures(result: _Record, eval_dir: Path) -> list[Path]:
    """The pictures eval.json lists, each a .gif or .png file inside ``eval_dir`` (a name
    that leaves it, through ``..``, an absolute path or a link, is refused: a report is
    passed around, and must carry nothing from outside its run)."""
    paths = []
    for i, name in enumerate(result.items("pictures", (str,), "file names")):
        where = f"{result.where}: pictures[{i}]"
        path = inside(eval_dir, name, where)
        if path.suffix not in _MIME:
            raise UserError(f"{where}: '{name[:200]}' is not a .gif or .png picture")
        problem = not_a_file(path)
        if problem is not None:
            raise UserError(f"{eval_dir}: {name[:200]} is listed in eval.json but "
                            + ("missing" if problem == "no such file" else problem))
        paths.append(path)
    return paths


def build(run_dir: Path) -> str:
    """The page. Every figure is type-checked before it is formatted and every text from the
    run directory is HTML-escaped (docs/evaluation.md, "The report"). The files' fields are
    read in one fixed order, so a run with several bad fields always names the same one."""
    summary = _Record(str(run_dir / rundir.SUMMARY), rundir.read_summary(run_dir))
    config = rundir.read_config_text(run_dir)
    eval_dir = run_dir / rundir.EVAL_DIR
    eval_path = eval_dir / "eval.json"
    if not os.path.lexists(eval_path):
        raise UserError(f"{run_dir}: no evaluation yet; run npcskills eval {run_dir} first")
    loaded = read_json(eval_path, follow=False)
    result = _Record(str(eval_path), loaded)
    skills = result.records("skills")
    head, rows = _skills_table(summary, skills, eval_path.name)
    facts = _facts(summary, result, skills)
    failure_html = _failure_section(summary)
    gif_html, plot_html = _gallery(_pictures(result, eval_dir))
    env = summary.text_or_none("env")
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<title>npcskills report: {html.escape(run_dir.name)}</title>
<style>{_STYLE}</style></head><body>
<h1>{html.escape(run_dir.name)}</h1>
<p class="sub">{html.escape(summary.text("algorithm"))} on {html.escape(str(env))}:
{summary.integer("skills")} skills, epsilon {summary.number("epsilon"):g};
evaluated over {result.integer("episodes")} episodes (seed {result.integer("seed")})</p>
<section id="skills"><h2>Skills</h2>{_table(head, rows)}
<ul>{"".join(f"<li>{html.escape(f)}</li>" for f in facts)}</ul></section>
<section id="gifs"><h2>Every skill in motion</h2>{gif_html}</section>
{failure_html}
<section id="plots"><h2>Plots</h2>{plot_html}</section>
<section id="config"><details><summary>Config</summary><pre>{html.escape(config)}</pre>
</details></section>
</body></html>
"""


def _skills_table(
    summary: _Record, skills: list[_Record], eval_name: str
) -> tuple[list[str], list[list[str]]]:
    """The skills table's head and rows: training's KL and weight beside eval's figures."""
    kl = summary.numbers_or_none("kl_estimates")
    weights = summary.numbers_or_none("imitation_weights")
    if len(kl) < len(skills) or len(weights) < len(skills):
        raise UserError(f"{summary.where}: {len(kl)} KL estimates and {len(weights)} imitation "
                        f"weights for the {len(skills)} skills of {eval_name}")
    styles = [skill.numbers_by_name("style") for skill in skills]
    style = sorted(styles[0]) if styles else []
    rows = []
    for z, (skill, values) in enumerate(zip(skills, styles)):
        rows.append(
            [
                str(z),
                _num(kl[z]),
                _num(weights[z], 2),
                f"{skill.number('task_metric'):.2f} ± {skill.number('task_metric_std'):.2f}",
                _num(skill.number_or_none("imitation_divergence"), 2),
                *(_num(values.get(f)) for f in style),
            ]
        )
    return ["skill", "KL", "weight", "task", "imitation div.", *style], rows


def _facts(summary: _Record, result: _Record, skills: list[_Record]) -> list[str]:
    """The lines under the skills table, in page order."""
    expert = result.record("expert")
    sf = result.record("successor_feature_distance")
    facts = [
        f"expert traces' task metric: {_num(expert.number_or_none('task_metric'))}; divergence "
        f"floor (expert half against half): "
        f"{_num(expert.number_or_none('imitation_divergence_floor'), 2)}",
        f"successor-feature distance: mean pairwise {sf.number('mean_pairwise'):.3f}, "
        f"minimum {sf.number('min_pairwise'):.3f}",
        f"ratio L1 pairwise (offline): {summary.number('ratio_l1_pairwise'):.3f}",
    ]
    if result.has("blocked"):
        blocked = result.record("blocked").number("any_skill_success")
        facts.append(f"blocked runner: any-skill success {blocked:.2f}")
    if result.has("baseline"):
        b = result.record("baseline")
        facts.append(
            f"baseline {b.text('algorithm')} ({b.data.get('run_id')}): successor-feature "
            f"distance {b.record('successor_feature_distance').number('mean_pairwise'):.3f}"
        )
    facts += _training_facts(summary)
    ident = result.number_or_none("skill_identifiability") if result.has(
        "skill_identifiability") else None
    if ident is not None and skills:
        facts.append(f"skill identifiability in rollouts: {ident:.2f}"
                     f" (chance {1 / len(skills):.2f})")
    return facts


def _training_facts(summary: _Record) -> list[str]:
    """What summary.json says of the constraints and of the policies' selection."""
    facts = []
    met = summary.flag_or_none("constraints_met") if summary.has("constraints_met") else None
    if met is not None:
        within = summary.items("kl_within_eps", (bool,), "true or false")
        facts.append(
            "KL constraints met (unclipped KL <= 1.1 epsilon for every skill)" if met else
            "KL constraints NOT met for skills "
            + ", ".join(str(z) for z, ok in enumerate(within) if not ok)
        )
    if summary.data.get("policy_selection") is not None:
        chosen = summary.record("policy_selection")
        steps = chosen.items("chosen_step", (int,), "integers")
        facts.append(
            f"policies chosen by rollouts ({chosen.integer('episodes')} episodes per snapshot "
            "and skill, from seeds no evaluation draws): policy steps "
            + ", ".join(str(s) for s in steps)
        )
    # training's warnings on what the skills clone (runs from before them have neither key)
    indistinct = summary.text_or_none("expert_indistinct") if summary.has(
        "expert_indistinct") else None
    if indistinct:
        facts.append(f"warning: {indistinct}")
    for key in ("unlike_expert", "mixed_play"):
        if summary.has(key):
            facts += [f"warning: {line}" for line in summary.items(key, (str,), "text")]
    return facts


def _gallery(pictures: list[Path]) -> tuple[str, str]:
    """The GIFs' and the plots' HTML; the side-by-side ``skills.gif`` first, at its size."""
    gifs = [p for p in pictures if p.suffix == ".gif"]
    plots = [p for p in pictures if p.suffix == ".png"]
    gif_html = "".join(
        _image(g, g.stem.replace("_", " "), wide=g.name == "skills.gif")
        for g in sorted(gifs, key=lambda g: g.name != "skills.gif")
    )
    plot_html = "".join(_image(p, _CAPTIONS.get(p.name, p.name)) for p in plots)
    return gif_html, plot_html


def write_report(run_dir: Path) -> Path:
    page = build(run_dir)
    path = run_dir / "report.html"
    atomic_write_text(path, page)
    return path
