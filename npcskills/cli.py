"""The ``npcskills`` command line.

Every expected failure is an :class:`~npcskills.errors.NpcskillsError` that carries its exit
status (user mistakes 2, a diverged run or a failed parity check 1, Ctrl-C 130); :func:`main`
maps them in one place to one line on stderr. click's own usage errors also exit 2. Heavy
modules are imported inside the commands, so ``npcskills --help`` stays fast.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from npcskills import __version__
from npcskills.errors import NpcskillsError, UserError
from npcskills.flavors import FLAVORS

MAX_EPISODES = 1000
"""The most episodes per skill ``eval`` and ``demo`` run (the sweep's --eval-episodes bound):
a billion was accepted, and ran for ever."""
ORDER_OF_WORK = (
    "Order of work: init -> collect -> validate -> train -> eval -> report -> export -> demo"
)


class _InOrderOfWork(click.Group):
    """Lists the commands in the order they are defined here (the order of work)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(self.commands)


@click.group(
    cls=_InOrderOfWork,
    context_settings={"help_option_names": ["-h", "--help"]},
    epilog=ORDER_OF_WORK,
)
@click.version_option(__version__, prog_name="npcskills")
def cli() -> None:
    """Learn distinct NPC skills offline from recorded expert play."""


@cli.command("init")
@click.argument("character", default="runner", metavar="[CHARACTER]")
@click.option(
    "-o",
    "--out",
    "out",
    default="demo.yaml",
    show_default=True,
    type=click.Path(path_type=Path),
    help="Where to write the config.",
)
@click.option("--force", is_flag=True, help="Overwrite OUT if it exists.")
def init_command(character: str, out: Path, force: bool) -> None:
    """Write a commented starter config to train from.

    CHARACTER is runner (the default), walker, quadruped, or custom. A built-in
    character's starter is its demo and trains as is in a few minutes; `custom` is for a
    studio's own dataset and traces (character: null).

    \b
    Example: npcskills init runner -o demo.yaml && npcskills train demo.yaml
    """
    from npcskills.config.starter import write_starter

    write_starter(character, out, force=force)
    click.echo(f"wrote {out}; train it with: npcskills train {out}")


@cli.command("envs")
def envs_command() -> None:
    """List the characters with their observation features and actions.

    \b
    Example: npcskills envs
    """
    from npcskills import envs
    from npcskills.behaviours import behaviour_names

    for name in envs.CHARACTER_NAMES:
        cls = envs.character_class(name)
        click.echo(
            f"{name} ({envs.env_id(name)}): {len(cls.observation_names)} observation features, "
            f"{len(cls.action_names)} actions, control dt {cls.control_dt:g} s, "
            f"task metric {cls.task_metric_name}"
        )
        click.echo(f"  observations: {', '.join(cls.observation_names)}")
        click.echo(f"  actions:      {', '.join(cls.action_names)}")
        click.echo(f"  behaviours:   {', '.join(behaviour_names(name))}")


@cli.command("collect")
@click.argument("env")
@click.option(
    "-o",
    "--out",
    "out",
    required=True,
    type=click.Path(path_type=Path),
    help="Output: .npz for a dataset, or no suffix for a memory-mapped folder of .npy "
    "arrays; .npz or .csv with --state-only.",
)
@click.option(
    "--behaviour",
    default="mixed",
    show_default=True,
    help="expert, a style name, random, or mixed (see `npcskills envs`).",
)
@click.option("--episodes", default=100, show_default=True, type=int)
@click.option("--seed", default=0, show_default=True, type=int)
@click.option(
    "--state-only", is_flag=True, help="Write expert traces (states only), not a dataset."
)
@click.option("--quiet", is_flag=True, help="No progress bar.")
def collect_command(
    env: str, out: Path, behaviour: str, episodes: int, seed: int, state_only: bool, quiet: bool
) -> None:
    """Run a scripted behaviour in ENV and write what it did.

    \b
    Example: npcskills collect runner -o runner-mixed.npz --episodes 200
    (an OUT without a suffix is written as a memory-mapped folder of .npy arrays)
    """
    from npcskills.data.collect import collect, dataset_to_traces
    from npcskills.data.npyfolder import check_replaceable
    from npcskills.envs import character_class
    from npcskills.fileio import ensure_writable

    character_class(env)
    suffix = out.suffix.lower()
    allowed = (".npz", ".csv") if state_only else (".npz", "")
    if suffix not in allowed:
        raise UserError(
            f"{out}: the output must end in "
            + (".npz or .csv" if state_only else ".npz, or have no suffix (a memory-mapped folder)")
        )
    if suffix == "":
        check_replaceable(out)  # before minutes of collection, and again when it is written
    ensure_writable(out.parent / f"{out.name}.npz" if suffix == "" else out)
    dataset, summary = collect(env, behaviour, episodes, seed, progress=not quiet)
    if state_only:
        dataset_to_traces(dataset).save(out)
    else:
        dataset.save(out)
    click.echo(summary.line())
    click.echo(f"wrote {out}")


@cli.command("validate")
@click.argument("config", required=False, type=click.Path(path_type=Path))
@click.option("--dataset", type=click.Path(path_type=Path), help="Offline dataset (.npz).")
@click.option("--traces", type=click.Path(path_type=Path), help="Expert traces (.npz, .csv).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE", help="As for train.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as one JSON object.")
def validate_command(
    config: Path | None, dataset: Path | None, traces: Path | None,
    overrides: tuple[str, ...], as_json: bool,
) -> None:
    """Check CONFIG and its data before a long training (exit 0 clean, 1 warnings, 2 errors).

    \b
    Example: npcskills validate demo.yaml --traces my_route.csv
    """
    from npcskills.validate import run_validate, show

    sys.exit(show(run_validate(config, dataset, traces, overrides), as_json))


@cli.command("train")
@click.argument("config", required=False, type=click.Path(path_type=Path))
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    help="Run directory (default: runs/<character>-<algorithm>-<time>).",
)
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a config key (dotted for nested keys); repeatable.",
)
@click.option(
    "--resume",
    type=click.Path(file_okay=False, path_type=Path),
    help="Continue the run in this directory from its last checkpoint.",
)
@click.option(
    "--allow-dataset-change",
    is_flag=True,
    help="With --resume: go on although the dataset or traces changed since the run started.",
)
@click.option("--quiet", is_flag=True, help="No progress bar or log lines on stderr.")
def train_command(
    config: Path | None,
    out: Path | None,
    overrides: tuple[str, ...],
    resume: Path | None,
    allow_dataset_change: bool,
    quiet: bool,
) -> None:
    """Learn the skills described by CONFIG (a YAML file).

    `npcskills init` writes a CONFIG to start from; a built-in character's data is
    collected (and cached) by train itself.

    \b
    Example: npcskills train demo.yaml --set skills=3
    """
    from npcskills.evaluate.selection import select_policies
    from npcskills.train.lifecycle import train
    from npcskills.train.summary import skills_table

    result = train(config, overrides, out=out, resume=resume, quiet=quiet,
                   allow_data_change=allow_dataset_change, selector=select_policies)
    summary = result.summary
    # a run from a game's own files has no character: name its dataset instead
    source = summary["env"] or f"the dataset {Path(summary['data']['dataset']).name}"
    click.echo(f"run directory: {result.run_dir}")
    click.echo(
        f"{summary['algorithm']} on {source}: {summary['skills']} skills, epsilon "
        f"{summary['epsilon']:g}, ratio L1 pairwise {summary['ratio_l1_pairwise']:.3f}, "
        f"{summary['wall_seconds']:.0f} s"
    )
    click.echo(skills_table(summary))


@cli.command("eval")
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--episodes", default=10, show_default=True,
              type=click.IntRange(min=2, max=MAX_EPISODES))
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0))
@click.option(
    "--baseline",
    type=click.Path(path_type=Path),
    help="Another run (e.g. the smodice baseline) to evaluate on the same seeds.",
)
@click.option(
    "--blocked", is_flag=True, help="Runner: also test with a blocker on the straight line."
)
def eval_command(
    run_dir: Path, episodes: int, seed: int, baseline: Path | None, blocked: bool
) -> None:
    """Run every skill of RUN_DIR in its simulator; write RUN_DIR/eval/ and print a table.

    \b
    Example: npcskills eval runs/runner-doi-20250101-120000 --episodes 10
    """
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # headless MuJoCo pictures; before mujoco loads
    from npcskills.evaluate.command import run_eval

    _, text = run_eval(run_dir, episodes, seed, baseline, blocked)
    click.echo(text)
    click.echo(f"wrote {run_dir / 'eval'}")


@cli.command("report")
@click.argument("run_dir", type=click.Path(path_type=Path))
def report_command(run_dir: Path) -> None:
    """Write RUN_DIR/report.html: config, skills, GIFs and plots in one self-contained page.

    \b
    Example: npcskills report runs/runner-doi-20250101-120000
    """
    from npcskills.evaluate.report import write_report

    click.echo(f"wrote {write_report(run_dir)}")


@cli.command("export")
@click.option(
    "--run",
    "run_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Run directory (default: the most recent completed run under ./runs).",
)
@click.option("--format", "fmt", required=True, help="Asset format (onnx).")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    help="Output folder (default: RUN_DIR/onnx/; RUN_DIR/onnx-FLAVOR/ for another flavor).",
)
@click.option(
    "--opset",
    type=int,
    help="ONNX opset (default: "
    + "; ".join(f"{f.default_opset} for {f.name}" for f in FLAVORS.values())
    + ").",
)
@click.option(
    "--flavor",
    type=click.Choice(list(FLAVORS)),
    default="native",
    show_default=True,
    help="Tensor contract: " + "; ".join(f"{f.name}: {f.description}" for f in FLAVORS.values()),
)
@click.option("--bundle", is_flag=True, help="Also write one model of every skill (skill input).")
@click.option(
    "--strict-parity",
    is_flag=True,
    help="Refuse the export when far-out inputs (features at +-1e3, +-1e6) miss the parity "
    "tolerance too; by default they are reported, and only the dataset's rows and their range "
    "refuse.",
)
def export_command(
    run_dir: Path | None, fmt: str, out: Path | None, opset: int | None, flavor: str,
    bundle: bool, strict_parity: bool,
) -> None:
    """Export the skills of a trained run as engine assets, after a parity check.

    \b
    Example: npcskills export --format onnx --run runs/runner-doi-20250101-120000 --bundle
    """
    from npcskills.exporters import backend

    export = backend(fmt)
    result = export(run_dir, out, opset=opset, flavor=flavor, bundle=bundle,
                    strict_parity=strict_parity)
    click.echo(f"exported {result.run_dir} ({result.flavor}, opset {result.opset}) to {result.out}")
    for entry in result.files:
        click.echo(f"  {entry['file']:<13} sha256 {entry['sha256'][:16]}  "
                   f"{entry['bytes']:>8} bytes")
    click.echo(f"  {result.parity_line}")
    click.echo(f"  manifest.json lists them; npcskills.runtime.SkillSet.load('{result.out}')")
    if result.kit:
        click.echo(f"  integration: {', '.join(result.kit)} (start with INTEGRATION.md)")


@cli.command("demo")
@click.argument("export_dir", type=click.Path(path_type=Path))
@click.option("--episodes", default=3, show_default=True,
              type=click.IntRange(min=1, max=MAX_EPISODES))
@click.option("--gif", type=click.Path(dir_okay=False, path_type=Path), help="Write a GIF here.")
@click.option("--blocked", is_flag=True, help="Runner only: a blocker on the straight path.")
def demo_command(export_dir: Path, episodes: int, gif: Path | None, blocked: bool) -> None:
    """Run every exported skill in its character's simulator through onnxruntime alone.

    \b
    Example: npcskills demo runs/runner-doi-20250101-120000/onnx --gif skills.gif
    """
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # headless MuJoCo pictures; before envs load
    from npcskills.demo import format_table, run_demo

    report = run_demo(export_dir, episodes=episodes, gif=gif, blocked=blocked)
    click.echo(format_table(report))
    if gif is not None:
        click.echo(f"wrote {gif} ({report.gif_bytes} bytes, {report.gif_seconds:.1f} s)")


@cli.command("record")
@click.argument("character")
@click.option(
    "-o",
    "--out",
    "out",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Expert traces to write (.csv or .npz); the input log goes beside (NAME.inputs.json).",
)
@click.option("--episodes", type=int, help="Episodes to keep (default 5; a replay: the log's).")
@click.option("--seed", type=int, help="Session seed (default 0; a replay: the log's).")
@click.option(
    "--inputs",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Replay this input log headless instead of opening a window.",
)
@click.option("--force", is_flag=True, help="Replace OUT and its input log if they exist.")
def record_command(
    character: str, out: Path, episodes: int | None, seed: int | None, inputs: Path | None,
    force: bool,
) -> None:
    """Play CHARACTER in a window (keyboard or gamepad) and write the states as traces.

    \b
    Example: npcskills record runner -o me.csv --episodes 10
             npcskills record runner -o again.csv --inputs me.inputs.json
    """
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # the quadruped's frames; before mujoco loads
    from npcskills.record import record, summary

    session, log = record(character, out, episodes, seed, inputs, force)
    click.echo(summary(session))
    if session.log.episodes:
        click.echo(f"wrote {out}" + (f" and {log}" if log else ""))
    else:
        click.echo("no finished episode; nothing written")
from npcskills.sweep.command import sweep_command  # noqa: E402  (its own module; Ray is lazy)

cli.add_command(sweep_command)


def main() -> None:
    """Console entry point: every expected failure -> one line on stderr, its exit status."""
    try:
        cli.main(standalone_mode=False)
    except NpcskillsError as exc:
        click.echo(f"{exc.prefix}{exc}", err=True)
        sys.exit(exc.exit_code)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.UsageError as exc:
        command = exc.ctx.command_path if exc.ctx else "npcskills"
        click.echo(f"error: {exc.format_message()} (see '{command} --help')", err=True)
        sys.exit(2)
    except click.ClickException as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        sys.exit(130)
    except OSError as exc:  # the file system's limits, wherever a file was touched
        from npcskills.fileio import os_error_reason, short_path

        reason = os_error_reason(exc)
        if reason is None:
            raise
        click.echo(f"error: {short_path(exc.filename or 'a file')}: {reason}", err=True)
        sys.exit(UserError.exit_code)


if __name__ == "__main__":
    main()
