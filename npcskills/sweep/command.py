"""The ``npcskills sweep`` command (registered in npcskills/cli.py)."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import click

from npcskills.errors import UserError


@click.command("sweep")
@click.argument("config", required=False, type=click.Path(path_type=Path))
@click.option(
    "--grid", "grid", multiple=True, metavar="KEY=V1,V2,...",
    help="A config key and its values (repeatable: the trials are every combination).",
)
@click.option(
    "--seeds", default=1, show_default=True, type=int,
    help="Seeds per grid point: the config's seed, +1, +2, ...",
)
@click.option(
    "--set", "overrides", multiple=True, metavar="KEY=VALUE",
    help="Override a config key for every trial; repeatable.",
)
@click.option(
    "--out", type=click.Path(file_okay=False, path_type=Path),
    help="Sweep directory (default: sweeps/<config>-<time>).",
)
@click.option(
    "--address", default=None, metavar="ADDR",
    help="An existing Ray cluster ('auto', or ray://host:port); default: Ray starts here.",
)
@click.option(
    "--cpus-per-trial", default=1.0, show_default=True,
    type=click.FloatRange(min=0.01, max=1024),
    help="CPUs Ray reserves per trial: the trials run concurrently up to the CPUs there are.",
)
@click.option(
    "--eval-episodes", default=10, show_default=True, type=int,
    help="Episodes per skill of each trial's eval (0: no eval); needs a character.",
)
@click.option(
    "--resume", type=click.Path(file_okay=False, path_type=Path),
    help="Continue the interrupted sweep in this directory: only unfinished trials run.",
)
def sweep_command(
    config: Path | None,
    grid: tuple[str, ...],
    seeds: int,
    overrides: tuple[str, ...],
    out: Path | None,
    address: str | None,
    cpus_per_trial: float,
    eval_episodes: int,
    resume: Path | None,
) -> None:
    """Train CONFIG over a grid of settings and seeds on Ray Tune; compare the runs.

    Each trial is an ordinary training run under the sweep directory's runs/, then an eval.
    The sweep writes sweep.json and sweep.html (the trade-off over epsilon and the
    recommended epsilon). Needs the [sweep] extra (Ray Tune).

    \b
    Example: npcskills sweep demos/runner.yaml --grid epsilon=0.5,1,2 --seeds 2
    """
    from npcskills.sweep.tune import require_ray

    require_ray()
    from npcskills.sweep.plan import make_plan
    from npcskills.sweep.tune import run_sweep

    if resume is not None:
        if config is not None or grid or overrides or out is not None:
            raise UserError("--resume DIR takes no CONFIG, --grid, --set or --out: "
                            "the sweep's plan is in DIR")
        content = run_sweep(resume, None, address=address, cpus_per_trial=cpus_per_trial)
    else:
        if config is None:
            raise UserError("give a CONFIG file (or --resume SWEEP_DIR)")
        plan = make_plan(config, grid, seeds, overrides, eval_episodes)
        stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
        sweep_dir = out if out is not None else Path("sweeps") / f"{config.stem}-{stamp}"
        click.echo(f"sweep directory: {sweep_dir} ({len(plan.trials)} trials)", err=True)
        content = run_sweep(sweep_dir, plan, address=address, cpus_per_trial=cpus_per_trial)
    click.echo(summary_table(content))


def summary_table(content: dict[str, Any]) -> str:
    """The trials' table and the recommendation, for the terminal."""
    from npcskills.sweep.page import HEAD, _rows

    rows = [HEAD] + _rows(content)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in
                       enumerate(zip(r, widths))) for r in rows]
    for trial in content["trials"]:
        if trial.get("error"):
            lines.append(f"{trial['name']} failed: {trial['error']}")
    for key, s in content["series"].items():
        rec = s["recommended_epsilon"]
        lines.append(
            f"recommended epsilon{f' ({key})' if key else ''}: "
            f"{'none qualifies' if rec is None else f'{rec:g}'}"
        )
    lines.append(f"rule: {content['rule']}")
    sweep_dir = Path(content["sweep_dir"])
    lines.append(f"wrote {sweep_dir / 'sweep.json'} and {sweep_dir / 'sweep.html'}")
    return "\n".join(lines)
