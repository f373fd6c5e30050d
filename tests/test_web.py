"""demos/web, the browser runtime: headless Chromium (system build, through Playwright) loads a
native bundle with onnxruntime-web, drives the runner with its JavaScript physics, and must
match onnxruntime's actions (max |diff| <= 1e-5) and pymunk's positions (within 5 cm)."""

from __future__ import annotations

import os
import shutil
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
import pytest
from npcskills.exporters.onnx import export
from numpy.typing import NDArray
from test_training import write_config
from test_web_server import WEB, serve_module

from npcskills import envs

CHROMIUM = next(
    (
        p
        for p in ("/usr/lib/chromium/chromium", shutil.which("chromium") or "")
        if p and os.path.isfile(p)
    ),
    None,
)
pytestmark = [
    pytest.mark.web,
    pytest.mark.skipif(CHROMIUM is None, reason="no system Chromium (apt-get install chromium)"),
    pytest.mark.skipif(
        not (WEB / "node_modules" / "onnxruntime-web" / "dist").is_dir(),
        reason="onnxruntime-web is not installed (cd demos/web && npm ci)",
    ),
]
sync_api = pytest.importorskip("playwright.sync_api", reason="the [web] extra is not installed")

ACTION_TOLERANCE = 1e-5
POSITION_TOLERANCE = 0.05  # m over an episode: the bar for mirroring the dynamics
STEPS = 200
RUNNER_CONTACT = 0.25 + 0.05  # m from a wall's centre line: the disc touches it
SHOT = os.environ.get("NPCSKILLS_WEB_SHOT")  # where to save a screenshot of the page, if set


@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from npcskills.train.lifecycle import train

    root = tmp_path_factory.mktemp("web_run")
    config = write_config(root / "c.yaml", root / "cache")
    run = train(config, out=root / "run", quiet=True).run_dir
    out = root / "onnx"
    export(run, out, bundle=True)
    return out


@pytest.fixture(scope="module")
def page(bundle: Path) -> Iterator[Any]:
    server = serve_module().make_server(bundle)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True)
            page = browser.new_page(viewport={"width": 700, "height": 640})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            external: list[str] = []
            page.on(
                "request",
                lambda r: (
                    external.append(r.url) if not r.url.startswith("http://127.0.0.1") else None
                ),
            )
            page.goto(f"http://127.0.0.1:{server.server_address[1]}/")
            page.wait_for_function("document.getElementById('status').textContent !== 'loading'")
            assert page.text_content("#status") == "ready", (page.text_content("#status"), errors)
            yield page
            assert not errors and not external, (errors, external)
            browser.close()
    finally:
        server.shutdown()


def _python_episode(
    skill: int, seed: int, session: ort.InferenceSession | None = None, behaviour: str = ""
) -> dict[str, Any]:
    """One episode in the Python simulator (pymunk): a skill through onnxruntime, or a
    scripted behaviour; its start, actions and positions (STEPS + 1, 2)."""
    from npcskills.behaviours import behaviour_factory
    from npcskills.data.collect import episode_seeds

    env = envs.make("runner")
    env_seed, rng = episode_seeds(seed, 0)
    obs, _ = env.reset(seed=env_seed)
    body = env.unwrapped._body
    start = tuple(body.position)
    controller = behaviour_factory("runner", behaviour)(env.unwrapped, rng) if behaviour else None
    positions, actions = [start], []
    for _ in range(STEPS):
        if controller is not None:
            action = controller.act(obs)
        else:
            assert session is not None
            action = session.run(None, {"obs": obs[None], "skill": np.array([skill])})[0][0]
        obs, *_ = env.step(action)
        actions.append(action.tolist())
        positions.append(tuple(body.position))
    return {"start": start, "actions": actions, "positions": np.array(positions)}


def _gap(browser: dict[str, Any], python: dict[str, Any]) -> NDArray[np.float64]:
    return np.linalg.norm(np.array(browser["positions"]) - python["positions"], axis=1)


def test_the_page_mirrors_the_runner_dynamics(page: Any) -> None:
    """The JavaScript physics under the actions of scripted episodes (the expert and every
    style: they run to the goal without touching a wall) stay within 5 cm of pymunk."""
    from npcskills.behaviours import behaviour_names
    from npcskills.envs.runner import RunnerEnv

    constants = page.evaluate("window.npcskills.constants")
    assert constants["observationNames"] == list(RunnerEnv.observation_names)
    env = RunnerEnv()
    for key, value in (
        ("controlDt", RunnerEnv.control_dt),
        ("substeps", RunnerEnv._substeps),
        ("maxForce", env.max_force),
        ("drag", env.drag),
        ("arenaSize", list(RunnerEnv.arena_size)),
        ("goalCenter", list(RunnerEnv.goal_center)),
        ("goalRadius", RunnerEnv.goal_radius),
        ("bodyRadius", RunnerEnv.body_radius),
        ("maxEpisodeSteps", 200),
        ("startCenter", list(RunnerEnv.start_center)),
        ("startHalfExtent", list(RunnerEnv.start_half_extent)),
    ):
        assert constants[key] == value, key
    worst = 0.0
    scripted = [b for b in behaviour_names("runner") if b not in ("random", "mixed")]
    for seed, behaviour in enumerate(scripted):
        python = _python_episode(0, seed, behaviour=behaviour)
        browser = page.evaluate(
            "([x, y, a]) => window.npcskills.simulate(x, y, a)",
            [*python["start"], python["actions"]],
        )
        assert not browser["touchedWall"], behaviour
        worst = max(worst, float(_gap(browser, python).max()))
    # pushed into the walls (random play), the crude contact model is off by this much
    walls = []
    for seed in range(3):
        python = _python_episode(0, 100 + seed, behaviour="random")
        browser = page.evaluate(
            "([x, y, a]) => window.npcskills.simulate(x, y, a)",
            [*python["start"], python["actions"]],
        )
        walls.append((browser["touchedWall"], float(_gap(browser, python).max())))
    print(
        f"web physics: {len(scripted)} scripted episodes, max position gap {worst:.3g} m; "
        f"random play (touched a wall, gap m): {walls}"
    )
    assert worst <= POSITION_TOLERANCE


def test_the_page_matches_onnxruntime(page: Any, bundle: Path) -> None:
    """Closed loop in the page (its model, its physics): the actions it took match
    onnxruntime's on the observations it saw; before any wall contact its positions match
    pymunk's."""
    session = ort.InferenceSession(str(bundle / "bundle.onnx"), providers=["CPUExecutionProvider"])
    skills = page.evaluate("window.npcskills.loaded.skills")
    worst_action, worst_position, compared = 0.0, 0.0, 0
    for skill in range(skills):
        for seed in (11, 12):
            python = _python_episode(skill, seed, session)
            browser = page.evaluate(
                "([s, x, y, n]) => window.npcskills.runEpisode(s, x, y, n)",
                [skill, *python["start"], STEPS],
            )
            obs = np.array(browser["observations"], dtype=np.float32)  # (STEPS, 6)
            reference = session.run(None, {"obs": obs, "skill": np.full(STEPS, skill)})[0]
            diff = float(np.abs(np.array(browser["actions"]) - reference).max())
            worst_action = max(worst_action, diff)
            gap = _gap(browser, python)
            r = RUNNER_CONTACT
            p = python["positions"]
            free = ~np.any((p < r) | (p > np.array([12.0, 8.0]) - r), axis=1)
            until = int(np.argmin(free)) if not free.all() else len(free)
            worst_position = max(worst_position, float(gap[:until].max()))
            compared += until
    print(
        f"web: max |action diff| {worst_action:.3g} over {skills * 2 * STEPS} steps; "
        f"max position gap {worst_position:.3g} m over {compared} steps before wall contact"
    )
    assert worst_action <= ACTION_TOLERANCE
    assert worst_position <= POSITION_TOLERANCE and compared >= 100
    # the batched call of the page (every skill at once) gives the same actions
    rows = np.array([[2.0, 4.0, 0.5, -0.1, 9.0, 0.0]] * skills, dtype=np.float32)
    batched = page.evaluate(
        "([o, s]) => window.npcskills.act(o, s)", [rows.ravel().tolist(), list(range(skills))]
    )
    expected = session.run(None, {"obs": rows, "skill": np.arange(skills)})[0]
    assert np.abs(np.array(batched).reshape(skills, 2) - expected).max() <= ACTION_TOLERANCE


def test_the_designer_picks_a_skill_and_plays(page: Any) -> None:
    options = page.eval_on_selector_all("#skill option", "els => els.map(e => e.value)")
    skills = page.evaluate("window.npcskills.loaded.skills")
    assert options == [*map(str, range(skills)), "all"]
    page.select_option("#skill", "1")
    page.evaluate("window.npcskills.play(60)")
    readout = page.text_content("#readout")
    assert readout.startswith("skill 1: t 3.00 s") and "action (" in readout
    page.select_option("#skill", "all")
    page.evaluate("window.npcskills.play(120)")
    lines = page.text_content("#readout").splitlines()
    assert [line.split(":")[0] for line in lines] == [f"skill {z}" for z in range(skills)]
    if SHOT:
        page.screenshot(path=SHOT, full_page=True)
