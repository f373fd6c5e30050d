"""Correctness of the DICE arithmetic: exact figures on synthetic and tabular problems.

The tabular problem goes through the real pipeline (files, ``prepare``, ``SkillTrainer``)
with one-hot states and linear networks (``hidden: []``), so the value function is a table
and full-batch training (``batch_size >= N``) optimises the exact objective. scipy solves the
same convex problem independently.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.optimize import minimize
from scipy.special import logsumexp

from npcskills.config.loading import config_from_dict
from npcskills.train import dice
from npcskills.train.data import prepare
from npcskills.train.trainer import SkillTrainer

GAMMA = 0.9


def test_kl_estimator_equals_exact_kl_on_synthetic_ratios() -> None:
    rng = np.random.default_rng(0)
    n = 1000  # d_O uniform over n samples, so d(i) = eta(i) / n
    eta_z = rng.gamma(2.0, size=(3, n))
    eta_z /= eta_z.mean(axis=1, keepdims=True)
    eta_e = rng.gamma(3.0, size=n)
    eta_e /= eta_e.mean()
    d_z, d_e = eta_z / n, eta_e / n
    exact = (d_z * np.log(d_z / d_e)).sum(axis=1)
    got = dice.kl_estimate(torch.tensor(np.log(eta_z)), torch.tensor(np.log(eta_e)))
    np.testing.assert_allclose(got.numpy(), exact, rtol=1e-10)
    same = dice.kl_estimate(torch.tensor(np.log(eta_z)), torch.tensor(np.log(eta_z)))
    np.testing.assert_allclose(same.numpy(), 0.0, atol=1e-12)


def test_ratio_helpers() -> None:
    e = torch.tensor([[1000.0, 1001.0, 999.0, 1000.0]])  # log(mean(exp(e))) would overflow
    log_eta = dice.log_ratios(e)
    assert torch.isfinite(log_eta).all()
    assert float(log_eta.exp().mean()) == pytest.approx(1.0, rel=1e-4)  # float32 near 1000
    loss = dice.kl_dual_loss(e, torch.zeros(1, 2), GAMMA)
    assert torch.isfinite(loss).all()
    assert float(dice.effective_sample_size(torch.zeros(1, 50))[0]) == pytest.approx(50.0)
    one_hot = torch.log(torch.tensor([[4.0, 1e-30, 1e-30, 1e-30]]))
    assert float(dice.effective_sample_size(one_hot)[0]) == pytest.approx(1.0)
    halves = torch.log(torch.tensor([[2.0, 2.0, 1e-30, 1e-30], [1e-30, 1e-30, 2.0, 2.0]]))
    assert dice.pairwise_l1(halves) == pytest.approx(2.0)  # disjoint halves score 2
    heads_agree = torch.log_softmax(torch.randn(1, 5, 3).expand(4, 5, 3), dim=-1)
    assert torch.allclose(dice.disdain_bonus(heads_agree), torch.zeros(5), atol=1e-6)
    heads_differ = torch.log_softmax(torch.randn(4, 5, 3) * 3, dim=-1)
    assert (dice.disdain_bonus(heads_differ) > 0).all()


def _tabular_files(
    tmp_path: Path,
    terminal_state: int | None = None,
    terminal_rate: float = 1.0,
    episodes: int = 150,
) -> tuple[Path, Path, dict[str, np.ndarray]]:
    """A random 6-state, 2-action MDP; D_O from a uniform behaviour, D_E from a biased one.

    With ``terminal_state``, entering that state by action 1 ends the episode with a terminal
    transition with probability ``terminal_rate`` (by action 0 the episode goes on from
    there, so the state is also observed); otherwise every episode runs to the time limit.
    """
    rng = np.random.default_rng(7)
    states, horizon = 6, 15
    p = rng.dirichlet(np.ones(states) * 0.5, size=(states, 2))  # P[s, a] -> s'
    eye = np.eye(states, dtype=np.float32)
    names = [f"s{i}" for i in range(states)]

    def rollouts(
        episodes: int, p_action_1: float
    ) -> tuple[list[int], list[int], list[int], list[int]]:
        s_list, a_list, n_list, ep_list = [], [], [], []
        for ep in range(episodes):
            s = int(rng.integers(2))  # initial states: 0 or 1
            for _ in range(horizon):
                a = int(rng.random() < p_action_1)
                s2 = int(rng.choice(states, p=p[s, a]))
                s_list.append(s), a_list.append(a), n_list.append(s2), ep_list.append(ep)
                if s2 == terminal_state and a == 1 and rng.random() < terminal_rate:
                    t_list.append(len(s_list) - 1)
                    break
                s = s2
        return s_list, a_list, n_list, ep_list

    t_list: list[int] = []
    s, a, s2, ep = rollouts(episodes, 0.5)
    n = len(s)
    ends = np.zeros(n, bool)
    ends[np.flatnonzero(np.diff(ep))] = True
    ends[-1] = True
    terminals = np.zeros(n, bool)
    terminals[t_list] = True  # none without a terminal state
    timeouts = ends & ~terminals
    dataset = tmp_path / "tabular.npz"
    np.savez(
        dataset,
        observations=eye[s],
        actions=(np.array(a, np.float32)[:, None] - 0.5),
        next_observations=eye[s2],
        terminals=terminals,
        timeouts=timeouts,
        episode_ids=np.array(ep),
        metadata=np.array(
            json.dumps(
                {
                    "env": None,
                    "observation_names": names,
                    "action_names": ["a"],
                    "action_low": [-1.0],
                    "action_high": [1.0],
                    "control_dt": 1.0,
                    "behaviour": "uniform",
                    "seed": 7,
                }
            )
        ),
    )
    t_list = []
    es, _, _, eep = rollouts(40, 0.9)
    traces = tmp_path / "expert.npz"
    np.savez(
        traces,
        observations=eye[es],
        episode_ids=np.array(eep),
        metadata=np.array(json.dumps({"env": None, "observation_names": names})),
    )
    tab = {"s": np.array(s), "s2": np.array(s2), "ep": np.array(ep), "terminals": terminals}
    return dataset, traces, tab


def _config(dataset: Path, traces: Path, **overrides: object) -> dict[str, object]:
    return {
        "algorithm": "smodice",
        "skills": 1,
        "seed": 0,
        "character": None,
        "data": {"dataset": str(dataset), "traces": str(traces)},
        "hidden": [],
        "batch_size": 100_000,
        "lr": 0.05,
        "gamma": GAMMA,
        "discriminator_steps": 300,
        "expert_value_steps": 3000,
        "outer_iterations": 0,
        "policy_steps": 0,
        "threads": 1,
    } | overrides


def _scipy_ratios(
    reward: np.ndarray, tab: dict[str, np.ndarray], gamma: float = GAMMA
) -> np.ndarray:
    """The exact minimiser of the KL dual over tabular V, solved independently: a terminal
    transition does not bootstrap (e = R - V(s) there)."""
    s, s2, ep = tab["s"], tab["s2"], tab["ep"]
    states = int(max(s.max(), s2.max())) + 1
    not_done = 1.0 - tab["terminals"]
    starts = np.concatenate([[0], np.flatnonzero(np.diff(ep)) + 1])
    s0 = s[starts]
    n = len(s)

    def objective(v: np.ndarray) -> tuple[float, np.ndarray]:
        e = reward + gamma * not_done * v[s2] - v[s]
        lse = logsumexp(e)
        w = np.exp(e - lse)  # softmax over the dataset
        grad = (1 - gamma) * np.bincount(s0, minlength=len(v)) / len(s0)
        grad += gamma * np.bincount(s2, weights=w * not_done, minlength=len(v))
        grad -= np.bincount(s, weights=w, minlength=len(v))
        return (1 - gamma) * v[s0].mean() + lse - np.log(n), grad

    result = minimize(
        objective,
        np.zeros(states),
        jac=True,
        method="L-BFGS-B",
        options={"gtol": 1e-12, "ftol": 1e-15, "maxiter": 10_000},
    )
    e = reward + gamma * not_done * result.x[s2] - result.x[s]
    return np.exp(e - logsumexp(e) + np.log(n))


def _phase0(
    tmp_path: Path,
    terminal_state: int | None = None,
    terminal_rate: float = 1.0,
    episodes: int = 150,
    **overrides: object,
) -> tuple[SkillTrainer, dict[str, np.ndarray]]:
    dataset, traces, tab = _tabular_files(tmp_path, terminal_state, terminal_rate, episodes)
    torch.set_num_threads(1)
    config = config_from_dict(_config(dataset, traces, **overrides))
    trainer = SkillTrainer(config, prepare(config, []))
    assert trainer.run()
    return trainer, tab


def _max_relative_error(ours: np.ndarray, exact: np.ndarray, tab: dict[str, np.ndarray]) -> float:
    """Largest relative ratio error where d_O has mass > 1e-3, per (s, s') pair (the ratios
    depend on both)."""
    pairs = tab["s"] * 6 + tab["s2"]
    mass = np.bincount(pairs, minlength=36) / len(pairs)
    keep = mass[pairs] > 1e-3
    return float((np.abs(ours[keep] - exact[keep]) / exact[keep]).max())


def test_phase0_ratios_match_the_exact_optimum(tmp_path: Path) -> None:
    trainer, tab = _phase0(tmp_path)
    reward = trainer.state.reward_expert[0].double().numpy()  # the discriminator's R_E on D_O
    exact = _scipy_ratios(reward, tab)
    ours = trainer.state.log_eta_expert[0].double().exp().numpy()
    rel = _max_relative_error(ours, exact, tab)
    assert rel < 0.05, f"max relative error {rel:.3f}"
    assert exact.std() > 0.1  # the problem is not trivial: the ratios do vary


def _scipy_ratios_absorbing(
    reward: np.ndarray, tab: dict[str, np.ndarray], count: int
) -> tuple[np.ndarray, float]:
    """The exact minimiser of the KL dual with the absorbing state (docs/method.md,
    "Terminals"), solved independently: a terminal transition s -> s_abs bootstraps from
    V(s_abs), and s_abs -> s_abs stands for ``count`` rows of the data. ``reward``: R_E of the
    N offline rows, then R_E(s_abs). Returns the N rows' ratios and the absorbing row's."""
    s, ep, done = tab["s"], tab["ep"], tab["terminals"]
    absorbing = 6
    s2 = np.where(done, absorbing, tab["s2"])  # terminals enter s_abs
    s_all = np.append(s, absorbing)  # the absorbing self-loop, last
    s2_all = np.append(s2, absorbing)
    weight = np.append(np.ones(len(s)), count)  # its multiplicity
    starts = np.concatenate([[0], np.flatnonzero(np.diff(ep)) + 1])
    s0 = s[starts]

    def objective(v: np.ndarray) -> tuple[float, np.ndarray]:
        e = reward + GAMMA * v[s2_all] - v[s_all]
        lse = logsumexp(e, b=weight)
        w = weight * np.exp(e - lse)  # the softmax over the rows the entries stand for
        grad = (1 - GAMMA) * np.bincount(s0, minlength=len(v)) / len(s0)
        grad += GAMMA * np.bincount(s2_all, weights=w, minlength=len(v))
        grad -= np.bincount(s_all, weights=w, minlength=len(v))
        return (1 - GAMMA) * v[s0].mean() + lse - np.log(weight.sum()), grad

    result = minimize(objective, np.zeros(7), jac=True, method="L-BFGS-B",
                      options={"gtol": 1e-12, "ftol": 1e-15, "maxiter": 10_000})
    v = result.x
    e = reward + GAMMA * v[s2_all] - v[s_all]
    eta = np.exp(e - logsumexp(e, b=weight) + np.log(weight.sum()))
    return eta[:-1], float(eta[-1])


@pytest.mark.parametrize("absorbing_value", ["fitted", "exact"])
def test_phase0_ratios_with_terminals_match_the_absorbing_optimum(
    tmp_path: Path, absorbing_value: str
) -> None:
    """Entering state 4 by action 1 ends the episode (74 of 150 episodes): the trainer's
    ratios must be the exact optimum of the problem with its absorbing state, row by row,
    terminal rows and the absorbing state included, whether V(s_abs) is the table's entry
    or the dual's minimiser given the others (experimental.absorbing_value)."""
    trainer, tab = _phase0(tmp_path, terminal_state=4,
                           experimental={"absorbing_value": absorbing_value})
    done = tab["terminals"]
    assert done.sum() > 50 and trainer.data.absorbing > done.sum()
    reward = trainer.state.reward_expert[0].double().numpy()  # [N + 1]: the absorbing row last
    exact, exact_absorbing = _scipy_ratios_absorbing(reward, tab, trainer.data.absorbing)
    ours = trainer.state.log_eta_expert[0].double().exp().numpy()
    rel = _max_relative_error(ours[:-1], exact, tab)
    assert rel < 0.05, f"max relative error {rel:.3f}"
    assert abs(ours[-1] - exact_absorbing) <= 0.05 * exact_absorbing + 1e-3
    assert float(ours[:-1][done].mean()) > 0.01  # terminal rows keep a determined weight
    # KL(d_O || d_E) as uniform weights score it, over the rows the data stand for: the exact
    # figure, not a plain mean over the offline rows (which went negative on the walker)
    weight = np.append(np.ones(len(done)), trainer.data.absorbing)
    exact_all = np.append(exact, exact_absorbing)
    kl_exact = float((weight * -np.log(exact_all)).sum() / weight.sum())
    assert kl_exact > 0.01
    assert trainer.offline_kl_to_expert() == pytest.approx(kl_exact, rel=0.05)


def test_rare_expert_looking_terminals_get_the_absorbing_optimum(tmp_path: Path) -> None:
    """Terminals rare (43 rows in 29,703), entering state 4, which the expert visits too
    (8.8% of its states, 13.0% of the offline rows): the terminal rows' weights must match
    the exact optimum with the absorbing state, row by row, not whatever the values
    extrapolate to there (the walker's 45 terminal rows among 54k got a mean weight of 16.6)."""
    trainer, tab = _phase0(
        tmp_path, terminal_state=4, terminal_rate=0.03, episodes=2000,
        expert_value_steps=3000,
    )
    done = tab["terminals"]
    assert 20 <= done.sum() <= 100 and len(done) > 25_000
    reward = trainer.state.reward_expert[0].double().numpy()
    exact, exact_absorbing = _scipy_ratios_absorbing(reward, tab, trainer.data.absorbing)
    ours = trainer.state.log_eta_expert[0].double().exp().numpy()
    rel_terminal = float((np.abs(ours[:-1][done] - exact[done]) / exact[done]).max())
    assert rel_terminal < 0.05, f"terminal rows: max relative error {rel_terminal:.3f}"
    assert _max_relative_error(ours[:-1], exact, tab) < 0.05
    assert abs(ours[-1] - exact_absorbing) <= 0.05 * exact_absorbing + 1e-3


def test_doi_phase1_below_unit_imitation_weight_matches_the_exact_optimum(
    tmp_path: Path,
) -> None:
    """One Phase 1 at w = 0.3 with q fixed (no skill steps after the k-means start): every
    skill's ratios are the exact optimum of the KL dual on R_z / w, with
    R_z = (1 - w) log(|Z| q(z|s)) / |Z| + w log eta_E (docs/method.md: the division by w)."""
    w, skills = 0.3, 2
    trainer, tab = _phase0(
        tmp_path,
        algorithm="doi",
        skills=skills,
        imitation_weight=w,
        skill_init_steps=15,
        outer_iterations=1,
        value_steps=3000,
        skill_steps=0,
        disdain_heads=1,
    )
    heads = list(trainer.read.skill_log_probs(trainer.state))
    log_q = torch.cat(heads, dim=1)[0].double().numpy()  # [N, Z]
    log_eta_e = trainer.state.log_eta_expert[0].double().numpy()
    for z in range(skills):
        r_div = (log_q[:, z] + np.log(skills)) / skills
        reward = ((1 - w) * r_div + w * log_eta_e) / w
        exact = _scipy_ratios(reward, tab)
        ours = trainer.state.log_eta[z].double().exp().numpy()
        rel = _max_relative_error(ours, exact, tab)
        assert rel < 0.05, f"skill {z}: max relative error {rel:.3f}"
        # the reward is not the expert's: the optimum is far from eta_E
        assert np.abs(exact - np.exp(log_eta_e)).mean() > 0.1
    # and not one reward for both skills
    assert dice.pairwise_l1(trainer.state.log_eta) > 0.1


def test_pinned_imitation_weight_gives_every_skill_the_expert_ratios(tmp_path: Path) -> None:
    trainer, _ = _phase0(
        tmp_path,
        algorithm="doi",
        skills=3,
        imitation_weight=1.0,
        outer_iterations=2,
        value_steps=1000,
        skill_steps=10,
        skill_init_steps=10,
        disdain_heads=2,
        lr=0.005,
        expert_value_steps=4000,
    )
    eta_e = trainer.state.log_eta_expert[0].exp().numpy()
    # V_z starts at the optimum (0); Adam then wanders about lr around it (L1 0.001, max 0.005)
    # where a wrong Phase-1 reward moves the ratios by 0.1 or more
    for z in range(3):
        eta_z = trainer.state.log_eta[z].exp().numpy()
        np.testing.assert_allclose(eta_z, eta_e, rtol=1e-2, atol=1e-2)
        assert np.abs(eta_z - eta_e).mean() < 3e-3


def test_the_loop_starts_at_the_expert_ratios(tmp_path: Path) -> None:
    """At imitation weight 1 the Phase-1 reward is log eta_E, so before any value step the
    skills' ratios must be eta_E itself: V_z starts at 0, not at V_E (which would count the
    expert shaping twice and start sharper than eta_E: L1 0.13, KL 0.012 here)."""
    trainer, _ = _phase0(
        tmp_path,
        algorithm="doi",
        skills=2,
        imitation_weight=1.0,
        outer_iterations=1,
        value_steps=0,
        skill_steps=0,
        skill_init_steps=0,
        disdain_heads=1,
    )
    log_eta_e = trainer.state.log_eta_expert[0].double()
    assert log_eta_e.exp().std() > 0.1  # eta_E is not flat, so a doubled shaping would show
    for z in range(2):
        log_eta_z = trainer.state.log_eta[z].double()
        l1 = float((log_eta_z.exp() - log_eta_e.exp()).abs().mean())
        assert l1 < 1e-4, f"skill {z}: L1 {l1:.4f} to eta_E before any value step"
        assert trainer.metrics[0][f"train/kl/{z}"] == pytest.approx(0.0, abs=1e-5)


@pytest.fixture(scope="module")
def two_discriminators(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[SkillTrainer, dict[str, np.ndarray], np.ndarray]:
    """smodice with two members, gradient penalty 0: each member's own state discriminator,
    trained with balanced minibatches; also returns log(p_E(s) / p_O(s)) per state."""
    tmp = tmp_path_factory.mktemp("disc")
    trainer, tab = _phase0(
        tmp,
        skills=2,
        gradient_penalty=0.0,
        discriminator_steps=600,
        expert_value_steps=0,
        batch_size=20_000,  # minibatches drawn with replacement: sampling noise ~ 1/sqrt(B)
        lr=0.02,
    )
    expert_states = np.load(tmp / "expert.npz")["observations"].argmax(axis=1)
    p_o = np.bincount(tab["s"], minlength=6) / len(tab["s"])
    p_e = np.bincount(expert_states, minlength=6) / len(expert_states)
    return trainer, tab, np.log(p_e / p_o)


def test_state_discriminator_approaches_the_log_count_ratio(
    two_discriminators: tuple[SkillTrainer, dict[str, np.ndarray], np.ndarray],
) -> None:
    """Balanced binary cross-entropy is minimised by the logit log(p_E(s) / p_O(s)); one-hot
    states and a linear discriminator can represent it exactly."""
    trainer, tab, target = two_discriminators
    assert np.ptp(target) > 0.5  # the states do differ
    for m in range(2):
        r_e = trainer.state.reward_expert[m].double().numpy()
        per_state = np.array([r_e[tab["s"] == i].mean() for i in range(6)])
        np.testing.assert_allclose(per_state, target, atol=0.06, err_msg=f"member {m}")


def test_smodice_members_have_their_own_state_discriminator(
    two_discriminators: tuple[SkillTrainer, dict[str, np.ndarray], np.ndarray],
) -> None:
    """Independent experts (docs/method.md, smodice): each member's R_E comes from its own
    discriminator (own initialisation and minibatches), not one shared."""
    trainer, _, _ = two_discriminators
    assert trainer.state.reward_expert.shape == (2, trainer.data.n)
    gap = float((trainer.state.reward_expert[0] - trainer.state.reward_expert[1]).abs().max())
    assert gap > 1e-3, f"the members' R_E differ by at most {gap:g}"


def _random_mdp_files(
    tmp_path: Path, states: int, seed: int, actions: int = 3, rows: int = 20_000
) -> tuple[Path, Path, dict[str, np.ndarray]]:
    """A random MDP with one-hot states: D_O from uniform play (episodes of 20 steps from one
    of 4 initial states), D_E (100 episodes) from an expert that takes its favoured action
    per state 80% of the time. Returns the files and the tables the exact solution needs."""
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.ones(states) * 0.3, size=(states, actions))  # P[s, a] -> s'
    favoured = rng.integers(actions, size=states)
    horizon = 20
    eye = np.eye(states, dtype=np.float32)

    def rollouts(episodes: int, expert: bool) -> list[np.ndarray]:
        rec: list[list[int]] = [[], [], [], []]
        for ep in range(episodes):
            s = int(rng.integers(4))
            for _ in range(horizon):
                greedy = expert and rng.random() < 0.8
                a = int(favoured[s]) if greedy else int(rng.integers(actions))
                s2 = int(rng.choice(states, p=p[s, a]))
                for column, value in zip(rec, (s, a, s2, ep)):
                    column.append(value)
                s = s2
        return [np.array(column) for column in rec]

    s, a, s2, ep = rollouts(rows // horizon, expert=False)
    ends = np.append(np.diff(ep) != 0, True)
    names = [f"s{i}" for i in range(states)]
    dataset = tmp_path / "mdp.npz"
    np.savez(
        dataset,
        observations=eye[s],
        actions=np.eye(actions, dtype=np.float32)[a] * 2 - 1,
        next_observations=eye[s2],
        terminals=np.zeros(len(s), bool),
        timeouts=ends,
        episode_ids=ep,
        metadata=np.array(json.dumps({
            "env": None, "observation_names": names,
            "action_names": [f"a{i}" for i in range(actions)],
            "action_low": [-1.0] * actions, "action_high": [1.0] * actions,
            "control_dt": 1.0, "behaviour": "uniform", "seed": seed,
        })),
    )
    expert_s, _, _, expert_ep = rollouts(100, expert=True)
    traces = tmp_path / "mdp_expert.npz"
    np.savez(
        traces,
        observations=eye[expert_s],
        episode_ids=expert_ep,
        metadata=np.array(json.dumps({"env": None, "observation_names": names})),
    )
    tab = {"s": s, "s2": s2, "ep": ep, "terminals": np.zeros(len(s), bool), "expert_s": expert_s}
    return dataset, traces, tab


# the defaults' Phase-0 settings, and the runner's and the quadruped's own network size
# (demos/*.yaml; the walker takes the defaults). At 32x32 the KL estimate came out 14% low
# at seed 0 (0.0101 against 0.0117), so no demo uses it.
DEMO_PHASE0 = {"hidden": [128, 128], "discriminator_steps": 500}
DEMO_SIZES = {"hidden": [64, 64]}


@pytest.mark.parametrize(
    ("states", "seed", "settings"),
    [
        (40, 0, {}),
        pytest.param(40, 1, {}, marks=pytest.mark.slow),
        pytest.param(12, 0, {}, marks=pytest.mark.slow),
        pytest.param(12, 1, {}, marks=pytest.mark.slow),
        pytest.param(40, 0, DEMO_PHASE0, marks=pytest.mark.slow),
        pytest.param(40, 1, DEMO_PHASE0, marks=pytest.mark.slow),
        pytest.param(40, 0, DEMO_SIZES, marks=pytest.mark.slow),
        pytest.param(40, 1, DEMO_SIZES, marks=pytest.mark.slow),
    ],
)
def test_phase0_at_default_settings_recovers_the_exact_expert_ratios(
    tmp_path: Path, states: int, seed: int, settings: dict[str, object]
) -> None:
    """End to end, discriminator included: Phase 0 with the default networks and steps must
    land within 5% (mean relative error) of the exact optimum of the KL dual solved on the
    counts, R = log(p_E(s) / p_O(s)), and estimate KL(d_eta || d_O) within 10%. Before the
    one-sided gradient penalty and the annealed learning rate: 12-15% at 40 states, no better
    than uniform weights (12-13%), and KL overestimated by 40-120%."""
    dataset, traces, tab = _random_mdp_files(tmp_path, states, seed)
    torch.set_num_threads(1)
    config = config_from_dict({
        "algorithm": "smodice", "skills": 1, "seed": seed, "character": None,
        "data": {"dataset": str(dataset), "traces": str(traces)},
        "outer_iterations": 0, "policy_steps": 0, "threads": 1,
    } | settings)
    trainer = SkillTrainer(config, prepare(config, []))
    assert trainer.run()
    p_o = np.bincount(tab["s"], minlength=states) / len(tab["s"])
    p_e = np.bincount(tab["expert_s"], minlength=states) / len(tab["expert_s"])
    assert p_e.min() > 0  # every state is an expert state too, so R is finite
    exact = _scipy_ratios(np.log(p_e / p_o)[tab["s"]], tab, gamma=config.ratios.gamma)
    ours = trainer.state.log_eta_expert[0].double().exp().numpy()
    keep = p_o[tab["s"]] > 1e-3
    rel = float(np.abs(ours[keep] - exact[keep]).mean() / exact[keep].mean())
    uniform = float(np.abs(1 - exact[keep]).mean() / exact[keep].mean())
    assert uniform > 0.1  # the ratios do vary: uniform weights are far off
    assert rel < 0.05, f"mean relative error {rel:.3f} (uniform weights: {uniform:.3f})"
    kl_ours, kl_exact = (float((x * np.log(x)).mean()) for x in (ours, exact))
    assert abs(kl_ours - kl_exact) < 0.1 * kl_exact, f"KL {kl_ours:.4f} vs exact {kl_exact:.4f}"


def test_the_in_place_ratio_pass_gives_the_same_bits() -> None:
    """The full-dataset pass writes e and log eta over its own buffers (no [Z, N]
    temporaries at 10M rows); the figures must not move by a single bit."""
    gen = torch.Generator().manual_seed(0)
    reward, value, next_value = (torch.randn(3, 5000, generator=gen) for _ in range(3))
    not_done = (torch.rand(5000, generator=gen) > 0.01).float()
    log_count = torch.zeros(5000)
    log_count[-1] = 4.0  # an absorbing row standing for e^4 rows
    e = dice.advantages(reward, value, next_value, not_done, 0.99)
    e_inplace = dice.advantages(reward, value, next_value.clone(), not_done, 0.99, inplace=True)
    assert torch.equal(e, e_inplace)
    for counts in (None, log_count):
        assert torch.equal(dice.log_ratios(e, counts),
                           dice.log_ratios(e.clone(), counts, inplace=True))
