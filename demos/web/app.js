// The page: load an npcskills export (native flavor, bundle.onnx + manifest.json) with
// onnxruntime-web, let a designer pick a skill, and drive the runner on the canvas.
// Nothing is fetched from outside this server: onnxruntime-web comes from node_modules/
// (installed by `npm ci`, see README.md), the export from ./export/ (or ?export=URL).
"use strict";

const COLORS = ["#d9502a", "#2a7bd9", "#2aa84a", "#a83ad9", "#d9a62a", "#2ab8c4", "#777777"];

function exportBase() {
  const param = new URLSearchParams(window.location.search).get("export") || "export/";
  return param.endsWith("/") ? param : param + "/";
}

async function loadExport(base) {
  const response = await fetch(base + "manifest.json");
  if (!response.ok) throw new Error(`${base}manifest.json: HTTP ${response.status}`);
  const manifest = await response.json();
  if (manifest.flavor !== "native") {
    throw new Error(`the export is flavor '${manifest.flavor}'; this page reads native exports`);
  }
  if (manifest.env !== "runner") {
    throw new Error(`the export drives the '${manifest.env}'; this page simulates the runner`);
  }
  const entry = manifest.files.find((f) => f.metadata["skill.index"] === "all");
  if (!entry) throw new Error("the export has no bundle.onnx: export it with --bundle");
  const meta = entry.metadata;
  const names = JSON.parse(meta["obs.names"]);
  if (JSON.stringify(names) !== JSON.stringify(RUNNER.observationNames)) {
    throw new Error(`obs.names ${meta["obs.names"]} are not the runner's features`);
  }
  if (Number(meta["control.dt"]) !== RUNNER.controlDt) {
    throw new Error(`control.dt ${meta["control.dt"]} is not the runner's ${RUNNER.controlDt}`);
  }
  const bytes = new Uint8Array(await (await fetch(base + entry.file)).arrayBuffer());
  // an absolute URL: the runtime imports its .mjs loader, and bare paths do not resolve
  ort.env.wasm.wasmPaths = new URL("node_modules/onnxruntime-web/dist/", document.baseURI).href;
  ort.env.wasm.numThreads = 1; // threads need a cross-origin-isolated page; one is plenty
  const session = await ort.InferenceSession.create(bytes, { executionProviders: ["wasm"] });
  return {
    manifest,
    meta,
    session,
    skills: Number(meta["skill.count"]),
    kl: JSON.parse(meta["train.kl_estimate"]),
  };
}

// One call for every row: obs (B, 6) float32 flattened, skill (B,) -> actions (B, 2).
async function act(loaded, observations, skills) {
  const rows = skills.length;
  const feeds = {
    obs: new ort.Tensor("float32", Float32Array.from(observations), [rows, 6]),
    skill: new ort.Tensor("int64", BigInt64Array.from(skills.map((s) => BigInt(s))), [rows]),
  };
  const out = await loaded.session.run(feeds);
  return out.action.data; // Float32Array (B * 2)
}

// Closed loop, no drawing: what the test compares with the Python simulator.
async function runEpisode(loaded, skill, x, y, steps) {
  const sim = new RunnerSim(x, y);
  const observations = [];
  const actions = [];
  let obs = sim.observation();
  for (let t = 0; t < steps; t++) {
    const a = await act(loaded, obs, [skill]);
    observations.push(Array.from(obs));
    actions.push(Array.from(a));
    obs = sim.step(a);
  }
  return {
    observations,
    actions,
    positions: sim.trail,
    touchedWall: sim.touchedWall,
    timeToGoal: Number.isFinite(sim.timeToGoal) ? sim.timeToGoal : null,
  };
}

// -- drawing ---------------------------------------------------------------------------------
function draw(canvas, npcs, highlight) {
  const ctx = canvas.getContext("2d");
  const [w, h] = RUNNER.arenaSize;
  const scale = Math.min((canvas.width - 20) / w, (canvas.height - 20) / h);
  const px = (x, y) => [10 + x * scale, canvas.height - 10 - y * scale];
  ctx.fillStyle = "#f5f5f0";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.strokeStyle = "#3c3c3c";
  ctx.lineWidth = 2;
  ctx.strokeRect(...px(0, h), w * scale, h * scale);
  const [sx, sy] = RUNNER.startCenter;
  const [ex, ey] = RUNNER.startHalfExtent;
  ctx.fillStyle = "#d2e1fa";
  ctx.fillRect(...px(sx - ex, sy + ey), 2 * ex * scale, 2 * ey * scale);
  const disc = (x, y, r, fill) => {
    ctx.beginPath();
    ctx.arc(...px(x, y), r * scale, 0, 2 * Math.PI);
    ctx.fillStyle = fill;
    ctx.fill();
  };
  disc(...RUNNER.goalCenter, RUNNER.goalRadius, "#b4e6b4");
  npcs.forEach((npc, i) => {
    const color = COLORS[npc.skill % COLORS.length];
    ctx.globalAlpha = highlight === null || highlight === i ? 1.0 : 0.35;
    ctx.strokeStyle = color;
    ctx.lineWidth = 2;
    ctx.beginPath();
    npc.sim.trail.forEach(([x, y], k) => (k ? ctx.lineTo(...px(x, y)) : ctx.moveTo(...px(x, y))));
    ctx.stroke();
    disc(npc.sim.x, npc.sim.y, RUNNER.bodyRadius, color);
    if (npc.action) {
      // the action: the push, drawn as an arrow of 1 m at full force
      const [x0, y0] = px(npc.sim.x, npc.sim.y);
      const [x1, y1] = px(npc.sim.x + npc.action[0], npc.sim.y + npc.action[1]);
      ctx.strokeStyle = "#222";
      ctx.beginPath();
      ctx.moveTo(x0, y0);
      ctx.lineTo(x1, y1);
      ctx.stroke();
    }
  });
  ctx.globalAlpha = 1.0;
}

function escapeText(s) {
  return String(s).replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
}

// -- the page --------------------------------------------------------------------------------
async function main() {
  const status = document.getElementById("status");
  const base = exportBase();
  let loaded;
  try {
    loaded = await loadExport(base);
  } catch (err) {
    status.textContent = `cannot load the export at ${base}: ${err.message}`;
    status.className = "error";
    throw err;
  }
  const pick = document.getElementById("skill");
  pick.innerHTML = "";
  for (let z = 0; z < loaded.skills; z++) {
    const option = document.createElement("option");
    option.value = String(z);
    option.textContent = `skill ${z}  (KL ${Number(loaded.kl[z]).toFixed(3)})`;
    pick.appendChild(option);
  }
  const all = document.createElement("option");
  all.value = "all";
  all.textContent = "all skills (one batched call)";
  pick.appendChild(all);
  document.getElementById("asset").innerHTML =
    `${escapeText(loaded.manifest.run_id)}: ${loaded.skills} skills, ` +
    `${escapeText(loaded.meta["train.algorithm"])}, epsilon ${escapeText(loaded.meta["train.epsilon"])}, ` +
    `${1 / RUNNER.controlDt} Hz, onnxruntime-web ${escapeText(ort.env.versions.web)}`;

  const canvas = document.getElementById("arena");
  const readout = document.getElementById("readout");
  let npcs = [];
  let playing = false;
  let timer = null;

  const restart = () => {
    const seed = Number(document.getElementById("seed").value) || 0;
    const [x, y] = startPosition(seed);
    const skills = pick.value === "all" ? [...Array(loaded.skills).keys()] : [Number(pick.value)];
    npcs = skills.map((skill) => ({ skill, sim: new RunnerSim(x, y), action: null }));
    draw(canvas, npcs, null);
    show();
  };
  const show = () => {
    const lines = npcs.map((n) => {
      const a = n.action ? `${n.action[0].toFixed(3)}, ${n.action[1].toFixed(3)}` : "-";
      const goal = Number.isFinite(n.sim.timeToGoal) ? `goal at ${n.sim.timeToGoal.toFixed(2)} s` : "";
      const wall = n.sim.touchedWall ? " wall contact: positions approximate from here" : "";
      return `skill ${n.skill}: t ${(n.sim.t * RUNNER.controlDt).toFixed(2)} s  action (${a})  ${goal}${wall}`;
    });
    readout.textContent = lines.join("\n");
  };
  // one control step of every NPC still in its episode: one batched model call
  const stepAll = async () => {
    const live = npcs.filter((n) => n.sim.t < RUNNER.maxEpisodeSteps);
    if (live.length === 0) return false;
    const obs = live.flatMap((n) => Array.from(n.sim.observation()));
    const actions = await act(loaded, obs, live.map((n) => n.skill));
    live.forEach((n, i) => {
      n.action = [actions[2 * i], actions[2 * i + 1]];
      n.sim.step(n.action);
    });
    return true;
  };
  const tick = async () => {
    if (!playing) return;
    playing = await stepAll();
    draw(canvas, npcs, null);
    show();
    if (playing) timer = setTimeout(tick, RUNNER.controlDt * 1000);
  };
  document.getElementById("play").onclick = () => {
    if (npcs.every((n) => n.sim.t >= RUNNER.maxEpisodeSteps)) restart();
    playing = !playing;
    if (playing) tick();
    else clearTimeout(timer);
  };
  document.getElementById("restart").onclick = () => {
    playing = false;
    clearTimeout(timer);
    restart();
  };
  pick.onchange = restart;
  document.getElementById("seed").onchange = restart;
  restart();
  status.textContent = "ready";
  status.className = "ready";

  // for tests and scripts: the same model and physics, without the timer
  window.npcskills.loaded = loaded;
  window.npcskills.act = (observations, skills) => act(loaded, observations, skills).then(Array.from);
  window.npcskills.runEpisode = (skill, x, y, steps) => runEpisode(loaded, skill, x, y, steps);
  window.npcskills.play = async (steps) => {
    // advance the shown episode by `steps` control steps at once (for screenshots)
    for (let i = 0; i < steps && (await stepAll()); i++);
    draw(canvas, npcs, null);
    show();
  };
}

// Open loop, no model: the physics alone under given actions (the test's mirror check).
function simulate(x, y, actions) {
  const sim = new RunnerSim(x, y);
  actions.forEach((a) => sim.step(a));
  return { positions: sim.trail, touchedWall: sim.touchedWall };
}

window.npcskills = { constants: RUNNER, simulate };
window.npcskills.ready = main();
