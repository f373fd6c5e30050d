// The runner's dynamics, written out from npcskills/envs/runner.py (pymunk, top-down).
//
// A disc of mass 1 kg pushed by force = action * max_force (its magnitude capped at
// max_force) against linear drag, 4 substeps per 0.05 s control step. Chipmunk, under pymunk,
// integrates each substep as: position += velocity * dt, then velocity += force / mass * dt,
// with the force computed from the velocity before the substep. Away from walls and obstacles
// this is the whole model, and this file reproduces it in float64: measured against pymunk,
// 0 m apart over 10 scripted episodes (see demos/web/README.md). Contacts (walls, obstacles)
// are NOT mirrored: Chipmunk's contact solver is not reproduced here, so the page marks an
// episode whose disc touches a wall, and from then on the positions are approximate.
"use strict";

const RUNNER = Object.freeze({
  observationNames: ["x", "y", "vx", "vy", "goal_dx", "goal_dy"],
  actionNames: ["force_x", "force_y"],
  controlDt: 0.05,
  substeps: 4,
  maxForce: 6.0,
  drag: 3.0,
  mass: 1.0,
  arenaSize: [12.0, 8.0],
  startCenter: [1.2, 4.0],
  startHalfExtent: [0.4, 0.6],
  goalCenter: [11.0, 4.0],
  goalRadius: 0.5,
  bodyRadius: 0.25,
  maxEpisodeSteps: 200,
});

class RunnerSim {
  constructor(x, y) {
    this.x = x;
    this.y = y;
    this.vx = 0.0;
    this.vy = 0.0;
    this.t = 0;
    this.timeToGoal = Infinity;
    this.touchedWall = false;
    this.trail = [[x, y]];
  }

  // float32 observation, as env.step returns it
  observation() {
    const [gx, gy] = RUNNER.goalCenter;
    return Float32Array.of(this.x, this.y, this.vx, this.vy, gx - this.x, gy - this.y);
  }

  step(action) {
    let ax = Math.min(1, Math.max(-1, action[0]));
    let ay = Math.min(1, Math.max(-1, action[1]));
    const norm = Math.hypot(ax, ay);
    if (norm > 1.0) {
      ax /= norm;
      ay /= norm;
    }
    const fx = ax * RUNNER.maxForce;
    const fy = ay * RUNNER.maxForce;
    const dt = RUNNER.controlDt / RUNNER.substeps;
    for (let i = 0; i < RUNNER.substeps; i++) {
      const accX = (fx - RUNNER.drag * this.vx) / RUNNER.mass;
      const accY = (fy - RUNNER.drag * this.vy) / RUNNER.mass;
      this.x += this.vx * dt;
      this.y += this.vy * dt;
      this.vx += accX * dt;
      this.vy += accY * dt;
      this.wall();
    }
    this.t += 1;
    const reached = Math.hypot(RUNNER.goalCenter[0] - this.x, RUNNER.goalCenter[1] - this.y);
    if (reached < RUNNER.goalRadius && !Number.isFinite(this.timeToGoal)) {
      this.timeToGoal = this.t * RUNNER.controlDt;
    }
    this.trail.push([this.x, this.y]);
    return this.observation();
  }

  // A stand-in for the walls (see the header): stop at the wall and bounce with restitution
  // 0.04 (Chipmunk multiplies the two shapes' elasticities, 0.2 x 0.2); friction is left out.
  wall() {
    const r = RUNNER.bodyRadius + 0.05; // wall segments are 0.05 m thick
    const [w, h] = RUNNER.arenaSize;
    if (this.x < r || this.x > w - r) {
      this.x = Math.min(w - r, Math.max(r, this.x));
      this.vx *= -0.04;
      this.touchedWall = true;
    }
    if (this.y < r || this.y > h - r) {
      this.y = Math.min(h - r, Math.max(r, this.y));
      this.vy *= -0.04;
      this.touchedWall = true;
    }
  }
}

// A start position in the start region from a small seeded generator (mulberry32); the
// Python simulator draws its own from numpy, so the test hands the page Python's starts.
function startPosition(seed) {
  let a = seed >>> 0;
  const next = () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
  const [cx, cy] = RUNNER.startCenter;
  const [ex, ey] = RUNNER.startHalfExtent;
  return [cx + (2 * next() - 1) * ex, cy + (2 * next() - 1) * ey];
}
