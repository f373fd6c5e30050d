"""Trainer speed: batched skill ensembles against a per-skill Python loop of the same math.

Both variants take KL-dual value steps (Phase 1) and weighted behaviour-cloning steps on the
runner's demo data, with |Z| skills and batch 512, at hidden widths 256 (the published
size), 128 (the demos') and 32, values and policies alike, one torch thread. "batched" is
``SkillTrainer``'s own step; "loop" keeps one single-member network and optimizer per skill
and steps them one after another. Each figure is the median of ``--repeats`` timed blocks.
Then, unless ``--skip-demos``, every demo config is trained end to end (data collection
included unless cached) and its wall time reported.

    python benchmarks/train_throughput.py [--skills 5] [--steps 100] [--skip-demos]
        [--demos quadruped]    # only these demos' wall times (the quadruped's goal: 600 s)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torch  # noqa: E402

from npcskills.config.loading import load_config  # noqa: E402
from npcskills.networks import EnsembleMLP, TanhGaussianPolicies  # noqa: E402
from npcskills.train import dice  # noqa: E402
from npcskills.train.data import prepare  # noqa: E402
from npcskills.train.phase0 import dual_step  # noqa: E402
from npcskills.train.trainer import SkillTrainer  # noqa: E402

DEMOS = Path(__file__).resolve().parent.parent / "demos"


def _time(fn: object, steps: int, repeats: int) -> float:
    """Median steps per second of ``fn`` over ``repeats`` blocks of ``steps`` calls."""
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            fn()  # type: ignore[operator]
        rates.append(steps / (time.perf_counter() - start))
    return statistics.median(rates)


def measure(skills: int, steps: int, repeats: int, hidden: int,
            config_path: Path = DEMOS / "runner.yaml", sets: tuple[str, ...] = ()
            ) -> dict[str, object]:
    width = f"[{hidden}, {hidden}]"  # both variants: the same value and policy networks
    config = load_config(config_path, [*sets, f"skills={skills}", f"networks.hidden={width}",
                                       f"networks.policy_hidden={width}"])
    torch.set_num_threads(1)
    trainer = SkillTrainer(config, prepare(config, []))
    ctx, state, d = trainer.context, trainer.state, trainer.data
    gamma, lr = config.ratios.gamma, config.optimiser.lr
    layers = config.policy_layers()
    reward = torch.randn(skills, d.rows) * 0.1  # [Z, R]; the values do not matter here
    weights = torch.rand(skills, d.n)  # [Z, N] behaviour-cloning weights, likewise
    policy = trainer.phases["policy"]

    def batched_value() -> None:
        dual_step(ctx, state, "values", state.networks.values, reward)

    def batched_policy() -> None:
        policy.step(state)

    hidden_layers = config.networks.hidden
    loop_values = [EnsembleMLP(1, d.value_in.width, hidden_layers, 1) for _ in range(skills)]
    loop_policies = [TanhGaussianPolicies(1, d.policy.width, d.unit_actions.width, layers)
                     for _ in range(skills)]
    value_opts = [torch.optim.Adam(m.parameters(), lr=lr) for m in loop_values]
    policy_opts = [torch.optim.Adam(m.parameters(), lr=lr) for m in loop_policies]

    def loop_value() -> None:
        for z in range(skills):  # the same math as phase0.dual_step, one skill at a time
            idx, log_count = ctx.sample.virtual_rows(1)
            e = dice.advantages(
                torch.gather(reward[z : z + 1], 1, idx),
                loop_values[z](d.value_in.gather(idx))[..., 0],
                loop_values[z](d.value_next_in.gather(idx))[..., 0],
                d.not_done[idx],
                gamma,
            )
            initial = loop_values[z](ctx.sample.initial_states(1))[..., 0]
            loss = dice.kl_dual_loss(e, initial, gamma, log_count).sum()
            value_opts[z].zero_grad()
            loss.backward()
            value_opts[z].step()

    def loop_policy() -> None:
        for z in range(skills):  # the same math as the policy phase's step, one skill a time
            idx = ctx.sample.indices(1, d.n)
            loss = -(
                torch.gather(weights[z : z + 1], 1, idx)
                * loop_policies[z].log_prob(d.policy.of(idx), d.unit_actions.gather(idx))
            ).mean()
            policy_opts[z].zero_grad()
            loss.backward()
            policy_opts[z].step()

    for fn in (batched_value, loop_value, batched_policy, loop_policy):  # warm up
        fn()
    result: dict[str, object] = {
        "skills": skills,
        "hidden": config.networks.hidden,
        "policy_hidden": layers,
        "batch": config.optimiser.batch_size,
    }
    for name, batched, loop in (
        ("value", batched_value, loop_value),
        ("policy", batched_policy, loop_policy),
    ):
        fast, slow = _time(batched, steps, repeats), _time(loop, steps, repeats)
        result[f"{name}_batched_steps_per_s"] = round(fast, 1)
        result[f"{name}_loop_steps_per_s"] = round(slow, 1)
        result[f"{name}_speedup"] = round(fast / slow, 2)
    return result


DEMO_WALL_GOAL_SECONDS = {"quadruped": 600.0}
"""Issue 8: the quadruped demo trains in at most 10 minutes on 2 cores."""


def demo_wall_times(names: list[str] | None = None) -> dict[str, float]:
    from npcskills.train.lifecycle import train

    times = {}
    with tempfile.TemporaryDirectory() as out:
        for config in sorted(DEMOS.glob("*.yaml")):
            if names and config.stem not in names:
                continue
            start = time.perf_counter()
            train(config, out=Path(out) / config.stem, quiet=True)
            times[config.stem] = round(time.perf_counter() - start, 1)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skills", type=int, default=5)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--hidden",
        type=int,
        nargs="+",
        default=[256, 128, 32],
        help="hidden widths to measure (256 is the published size)",
    )
    parser.add_argument("--skip-demos", action="store_true")
    parser.add_argument("--demos", nargs="+", help="train only these demos (default: all)")
    args = parser.parse_args()
    report: dict[str, object] = {"benchmark": "train_throughput", "threads": 1}
    report["steps"] = [measure(args.skills, args.steps, args.repeats, h) for h in args.hidden]
    if not args.skip_demos:
        walls = demo_wall_times(args.demos)
        report["demo_wall_seconds"] = walls
        report["demo_wall_goal_seconds"] = DEMO_WALL_GOAL_SECONDS
        report["demo_wall_goal_met"] = {
            name: walls[name] <= goal for name, goal in DEMO_WALL_GOAL_SECONDS.items()
            if name in walls
        }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
