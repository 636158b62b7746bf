// The 3D view of a placement: the arm at each sample's joint values (its collision shapes, or capsules
// between its joint origins for a robot without geometry), the task path before and after placement,
// the reached tool axis and the required one at every sample where the task asks for an orientation,
// the job's cell (obstacles, the floor, the base region), the world and base frames; a time slider with
// play/pause, orbit/pan/zoom, follow-the-tool and view presets. Everything is in the world frame the
// evaluation reports' placed targets are in (the task and its cell moved by the placement, Eq. 6; the
// robot at its base).
//
// three.js is vendored (console/vendor/three/) and loaded only where the browser has WebGL; without it
// the view is left out and the page keeps its 2D views. The page's own forward kinematics
// (kinematics.js) puts the arm where it is; the tool point it computes at every sample is exposed as
// `data-fk` on the view, so a test can hold it against the server's targets.

import { h, num } from "./dom.js";
import { apply, chainOf, forward, placementFrame } from "./kinematics.js";

const COLOURS = { background: 0xf4f6f8, link: 0x8ea3b7, base: 0x5a5a5a, obstacle: 0xcc6600, floor: 0xc9ced4, region: 0x2e8b57, keepOut: 0xc81e1e, before: 0x8a96a3, after: 0x1f5f8b, bad: 0xd0211b, near: 0xe0a000, tool: 0x7b2cbf, wanted: 0x3f8fc0, gap: 0x222222 };
const SPEEDS = [0.25, 0.5, 1, 2, 4];

// A browser keeps a few WebGL contexts alive (Chromium 16) and drops the oldest beyond them: a view whose
// page was left gives its context back when the next view is made. Only views that have been on the page
// count as left: one made but not yet attached (another preview still loading) is kept.
const live = new Set();
function releaseLeft() {
  for (const v of live) {
    if (!v.attached || v.canvas.isConnected) continue;
    v.renderer.dispose();
    v.renderer.forceContextLoss();
    live.delete(v);
  }
}

/** The WebGL context a canvas can have: WebGL 2, else WebGL 1, else none. */
function context(canvas) {
  const opts = { antialias: true, preserveDrawingBuffer: true };
  const gl2 = canvas.getContext("webgl2", opts);
  if (gl2) return { gl: gl2, level: 2 };
  const gl1 = canvas.getContext("webgl", opts) || canvas.getContext("experimental-webgl", opts);
  return gl1 ? { gl: gl1, level: 1 } : null;
}

/** The name results give part p (0 the base, i + 1 joint i's link): docs/robots.md, `joints[i].link`. */
function partName(robot, p) {
  if (p === 0) return "base";
  const j = robot.joints[p - 1];
  return j.link || j.name || `link${p}`;
}

/** What a sample's violations say, in words. */
function violationText(v) {
  const what = { reach: "reach (m)", joint_limit: "joint limit", orientation: "orientation (rad)", velocity: "velocity", effort: "effort" };
  return v.map((x) => `${what[x.kind] || x.kind} ${num(x.value, 3)} > ${num(x.limit, 3)}`).join(", ");
}

/**
 * `robot`: the robot document; `spec`: the job (its mount, tool, task orientation and cell);
 * `samples`: per sample {t, q} (a result's trajectory or a report's samples); `after`: the evaluation
 * report at `placement` (targets, violations, clearances); `before`: the one at the initial placement
 * (or null). Returns null where the browser has no WebGL.
 */
export async function view3d({ robot, spec, samples, after, before, placement, id = "view3d" }) {
  releaseLeft();
  const canvas = h("canvas", { class: "view3d-canvas" });
  const ctx = context(canvas);
  if (!ctx) return null;
  const THREE = await import("./vendor/three/three.module.min.js");
  const { OrbitControls } = await import("./vendor/three/addons/controls/OrbitControls.js");
  const { ConvexGeometry } = await import("./vendor/three/addons/geometries/ConvexGeometry.js");

  const chain = chainOf(robot, spec);
  const fk = samples.map((s) => forward(chain, s.q));
  const move = placementFrame(placement);
  const cell = spec.cell || {};
  const orientation = spec.task?.orientation;

  const renderer = new THREE.WebGLRenderer({ canvas, context: ctx.gl, antialias: true, preserveDrawingBuffer: true });
  const entry = { canvas, renderer, attached: false };
  live.add(entry);
  renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
  renderer.setClearColor(COLOURS.background, 1);
  const scene = new THREE.Scene();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x667788, 2.2));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(2, -3, 5);
  scene.add(sun);

  const v3 = (p) => new THREE.Vector3(p[0], p[1], p[2]);
  const matrixOf = (f) => new THREE.Matrix4().set(f.R[0][0], f.R[0][1], f.R[0][2], f.p[0], f.R[1][0], f.R[1][1], f.R[1][2], f.p[1], f.R[2][0], f.R[2][1], f.R[2][2], f.p[2], 0, 0, 0, 1);
  const material = (colour, opacity = 1) => new THREE.MeshStandardMaterial({ color: colour, roughness: 0.7, metalness: 0.05, transparent: opacity < 1, opacity, side: THREE.DoubleSide, depthWrite: opacity >= 1 });
  const placeRpy = (obj, s) => {
    const c = s.center || [0, 0, 0];
    obj.position.set(c[0], c[1], c[2]);
    const [r, p, y] = s.rpy || [0, 0, 0];
    // URDF's Rz(yaw)·Ry(pitch)·Rx(roll) is three's intrinsic order "ZYX".
    obj.rotation.set(r, p, y, "ZYX");
  };

  /** A bounded shape of the JSON (docs/robots.md#collision-geometry) as a mesh in its own frame. */
  function shapeMesh(shape, mat) {
    const [kind] = Object.keys(shape).filter((k) => k !== "name");
    const s = shape[kind];
    switch (kind) {
      case "sphere": {
        const m = new THREE.Mesh(new THREE.SphereGeometry(s.radius, 24, 16), mat);
        m.position.set(...s.center);
        return m;
      }
      case "capsule": {
        const [a, b] = [v3(s.from), v3(s.to)];
        const len = a.distanceTo(b);
        const m = new THREE.Mesh(len > 1e-9 ? new THREE.CapsuleGeometry(s.radius, len, 8, 20) : new THREE.SphereGeometry(s.radius, 24, 16), mat);
        m.position.copy(a.clone().add(b).multiplyScalar(0.5));
        if (len > 1e-9) m.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), b.clone().sub(a).normalize());
        return m;
      }
      case "box": {
        const m = new THREE.Mesh(new THREE.BoxGeometry(...s.size), mat);
        placeRpy(m, s);
        return m;
      }
      case "cylinder": {
        // three's cylinder stands along y; the document's along the shape's own z.
        const g = new THREE.CylinderGeometry(s.radius, s.radius, s.length, 32);
        g.rotateX(Math.PI / 2);
        const m = new THREE.Mesh(g, mat);
        placeRpy(m, s);
        return m;
      }
      case "convex":
        return new THREE.Mesh(new ConvexGeometry(s.points.map(v3)), mat);
      default:
        return null;
    }
  }

  // Everything drawn, and how far it reaches (to frame the camera and size the floor).
  const box = new THREE.Box3();
  const grow = (p) => box.expandByPoint(v3(p));
  grow(chain.base.p);
  for (const f of fk) f.skeleton.forEach(grow);
  for (const rep of [after, before]) for (const s of rep?.samples || []) grow(s.target);
  // The camera frames the arm and the path; the cell may reach past them (a person zooms out).
  const subject = box.clone();

  // The cell: its obstacles (the task's frame, moved by the placement).
  const obstacleMeshes = new Map();
  const halfspaces = [];
  for (const o of cell.obstacles || []) {
    if (o.halfspace) {
      halfspaces.push(o);
      continue;
    }
    const g = new THREE.Group();
    g.matrixAutoUpdate = false;
    g.matrix.copy(matrixOf(move));
    const mat = material(COLOURS.obstacle, 0.45);
    const m = shapeMesh(o, mat);
    if (!m) continue;
    g.add(m);
    scene.add(g);
    g.updateMatrixWorld(true);
    box.union(new THREE.Box3().setFromObject(g));
    obstacleMeshes.set(o.name, [mat]);
  }
  const size = box.getSize(new THREE.Vector3());
  const centre = box.getCenter(new THREE.Vector3());
  const span = Math.max(size.x, size.y, size.z, 0.5);
  // Half-spaces (a floor, a wall) as large squares on their planes, centred nearest the scene.
  for (const o of halfspaces) {
    const n = v3(o.halfspace.normal).normalize();
    const nw = v3(move.R.map((r) => r[0] * n.x + r[1] * n.y + r[2] * n.z));
    const offset = o.halfspace.offset + nw.dot(v3(move.p));
    const mat = material(COLOURS.floor, 0.55);
    const plane = new THREE.Mesh(new THREE.PlaneGeometry(span * 3, span * 3), mat);
    plane.quaternion.setFromUnitVectors(new THREE.Vector3(0, 0, 1), nw);
    plane.position.copy(centre.clone().sub(nw.clone().multiplyScalar(centre.dot(nw) - offset)));
    plane.renderOrder = -1;
    scene.add(plane);
    const grid = new THREE.GridHelper(span * 3, 30, 0x9aa3ad, 0xb8c0c8);
    grid.quaternion.copy(plane.quaternion).multiply(new THREE.Quaternion().setFromAxisAngle(new THREE.Vector3(1, 0, 0), Math.PI / 2));
    grid.position.copy(plane.position).add(nw.clone().multiplyScalar(1e-4 * span));
    scene.add(grid);
    obstacleMeshes.set(o.name, [mat]);
  }
  if (!halfspaces.length) {
    // No floor in the cell: a grid in the world's x–y plane under the scene, for scale.
    const grid = new THREE.GridHelper(span * 3, 30, 0x9aa3ad, 0xc8ced4);
    grid.rotation.x = Math.PI / 2;
    grid.position.set(centre.x, centre.y, Math.min(box.min.z, chain.base.p[2]));
    scene.add(grid);
  }
  // The base region and its keep-out polygons, at the height the placement gives the task frame's z = 0.
  const region = cell.base_region;
  if (region) {
    const flat = (poly, colour, opacity) => {
      const pts = poly.map(([x, y]) => v3(apply(move, [x, y, 0])));
      const line = new THREE.LineLoop(new THREE.BufferGeometry().setFromPoints(pts), new THREE.LineBasicMaterial({ color: colour }));
      scene.add(line);
      const shape = new THREE.Shape(poly.map(([x, y]) => new THREE.Vector2(x, y)));
      const fill = new THREE.Mesh(new THREE.ShapeGeometry(shape), new THREE.MeshBasicMaterial({ color: colour, transparent: true, opacity, side: THREE.DoubleSide, depthWrite: false }));
      fill.matrixAutoUpdate = false;
      fill.matrix.copy(matrixOf(move)).multiply(new THREE.Matrix4().makeTranslation(0, 0, 2e-4 * span));
      scene.add(fill);
    };
    flat(region.polygon, COLOURS.region, 0.18);
    for (const e of region.exclude || []) flat(e, COLOURS.keepOut, 0.3);
  }

  // The task path before (dashed) and after placement, and the target of the current sample.
  const pathLine = (rep, colour, dashed) => {
    const pts = rep.samples.map((s) => v3(s.target));
    const mat = dashed ? new THREE.LineDashedMaterial({ color: colour, dashSize: span / 60, gapSize: span / 80 }) : new THREE.LineBasicMaterial({ color: colour });
    const line = new THREE.Line(new THREE.BufferGeometry().setFromPoints(pts), mat);
    if (dashed) line.computeLineDistances();
    scene.add(line);
    const dots = new THREE.Points(new THREE.BufferGeometry().setFromPoints(pts), new THREE.PointsMaterial({ color: colour, size: 4, sizeAttenuation: false }));
    scene.add(dots);
  };
  if (before) pathLine(before, COLOURS.before, true);
  pathLine(after, COLOURS.after, false);
  const marker = new THREE.Mesh(new THREE.SphereGeometry(span / 120, 16, 12), new THREE.MeshBasicMaterial({ color: COLOURS.after }));
  scene.add(marker);

  // The world frame at the origin, the base frame at frame 0.
  const world = new THREE.AxesHelper(span / 8);
  scene.add(world);
  const baseAxes = new THREE.AxesHelper(span / 12);
  baseAxes.matrixAutoUpdate = false;
  baseAxes.matrix.copy(matrixOf(chain.base));
  scene.add(baseAxes);

  // The arm: each part's shapes in its frame, or capsules along the skeleton.
  const parts = [];
  const hasGeometry = (robot.base_collision || []).length || robot.joints.some((j) => (j.collision || []).length);
  const linkMaterials = [];
  if (hasGeometry) {
    const shapesOf = (p) => (p === 0 ? robot.base_collision || [] : robot.joints[p - 1].collision || []);
    for (let p = 0; p <= robot.joints.length; p++) {
      const mat = material(p === 0 ? COLOURS.base : COLOURS.link);
      linkMaterials.push([partName(robot, p), mat, p === 0 ? COLOURS.base : COLOURS.link]);
      const g = new THREE.Group();
      g.matrixAutoUpdate = false;
      for (const s of shapesOf(p)) {
        const m = shapeMesh(s, mat);
        if (m) g.add(m);
      }
      scene.add(g);
      parts.push(g);
    }
  }
  // Without geometry: a cylinder per skeleton segment and a ball per joint, their radius from the reach.
  const reach = fk[0].skeleton.reduce((sum, p, i, all) => (i ? sum + Math.hypot(...p.map((x, k) => x - all[i - 1][k])) : 0), 0);
  const radius = Math.min(0.06, Math.max(0.01, 0.03 * reach));
  const bones = [];
  if (!hasGeometry) {
    const mat = material(COLOURS.link);
    linkMaterials.push(["", mat, COLOURS.link]);
    for (let k = 0; k < fk[0].skeleton.length; k++) {
      const ball = new THREE.Mesh(new THREE.SphereGeometry(radius, 20, 14), mat);
      const rod = new THREE.Mesh(new THREE.CylinderGeometry(radius, radius, 1, 20), mat);
      scene.add(ball, rod);
      bones.push([ball, rod]);
    }
  }
  const toolArrow = new THREE.ArrowHelper(new THREE.Vector3(0, 0, 1), new THREE.Vector3(), span / 8, COLOURS.tool, span / 40, span / 80);
  toolArrow.visible = !!orientation;
  scene.add(toolArrow);
  // The required tool axis at every sample, as the report gives it (`required_axis`: the task's axis,
  // its axes along the great circle or its rotations' z, already turned by the placement like the
  // targets): a short stroke at each target along the path, and an arrow at the sample shown.
  const wanted = after.samples.map((s) => (s.required_axis ? v3(s.required_axis).normalize() : null));
  const anyWanted = wanted.some(Boolean);
  const wantedArrow = new THREE.ArrowHelper(new THREE.Vector3(0, 0, 1), new THREE.Vector3(), span / 6, COLOURS.after, span / 50, span / 100);
  wantedArrow.visible = false;
  scene.add(wantedArrow);
  let strokes = null;
  if (anyWanted) {
    const ends = [];
    after.samples.forEach((s, i) => {
      if (!wanted[i]) return;
      const a = v3(s.target);
      ends.push(a, a.clone().add(wanted[i].clone().multiplyScalar(span / 10)));
    });
    strokes = new THREE.LineSegments(new THREE.BufferGeometry().setFromPoints(ends), new THREE.LineBasicMaterial({ color: COLOURS.wanted }));
    scene.add(strokes);
  }

  // The segment between the closest pair's two nearest points (the report's `closest_points`), drawn
  // over everything: the pair's shapes are often inside the arm's or behind an obstacle.
  const gapMaterial = new THREE.LineBasicMaterial({ color: COLOURS.gap, depthTest: false, transparent: true });
  const gap = new THREE.Line(new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(), new THREE.Vector3()]), gapMaterial);
  const gapEnds = [0, 1].map(() => new THREE.Mesh(new THREE.SphereGeometry(span / 200, 12, 8), new THREE.MeshBasicMaterial({ color: COLOURS.gap, depthTest: false, transparent: true })));
  // Its vertices move with the sample shown: never culled by the bounds they had when made.
  gap.frustumCulled = false;
  for (const o of [gap, ...gapEnds]) {
    o.renderOrder = 10;
    o.visible = false;
    scene.add(o);
  }

  // Camera and controls: z up, as the robot documents and the task are.
  const camera = new THREE.PerspectiveCamera(40, 1.5, span / 200, span * 30);
  camera.up.set(0, 0, 1);
  const controls = new OrbitControls(camera, canvas);
  controls.enableDamping = false;
  // The arm's shapes reach past its joint origins: frame them too, as they stand at the first sample.
  pose(samples[0].q);
  for (const o of [...parts, ...bones.flat()]) {
    o.updateMatrixWorld(true);
    subject.union(new THREE.Box3().setFromObject(o));
  }
  const radiusFit = Math.max(subject.getSize(new THREE.Vector3()).length() / 2, 0.3);
  const distance = radiusFit / Math.sin((camera.fov * Math.PI) / 360);
  const look = (dir) => {
    const d = new THREE.Vector3(...dir).normalize();
    controls.target.copy(current ? current.target : subject.getCenter(new THREE.Vector3()));
    camera.position.copy(controls.target).add(d.multiplyScalar(distance));
    camera.updateProjectionMatrix();
    controls.update();
    render();
  };
  let current = null;

  // The page around the canvas.
  const slider = h("input", { type: "range", id: `${id}-slider`, min: 0, max: samples.length - 1, step: 1, value: 0, "aria-label": "sample" });
  const play = h("button", { type: "button", class: "secondary", id: `${id}-play` }, "Play");
  const speed = h("select", { id: `${id}-speed`, "aria-label": "speed" }, SPEEDS.map((s) => h("option", { value: String(s), selected: s === 1 }, `${s}×`)));
  const follow = h("input", { type: "checkbox", id: `${id}-follow` });
  const time = h("span", { class: "view3d-time", id: `${id}-time` });
  const note = h("p", { class: "view3d-note", id: `${id}-note` });
  const presets = [
    ["top", [0, -1e-3, 1]],
    // A little from above, so that the floor shows as a floor.
    ["front", [0, -1, 0.2]],
    ["side", [1, 0, 0.2]],
  ].map(([name, dir]) => h("button", { type: "button", class: "secondary", "data-view": name, onclick: () => look(dir) }, name));
  const node = h(
    "div",
    { class: "view3d", id, "data-webgl": String(ctx.level), "data-fk": JSON.stringify(fk.map((f) => f.tool)), "data-fk-axis": JSON.stringify(fk.map((f) => f.axis)), "data-sample": "0" },
    h("div", { class: "view3d-stage" }, canvas),
    h("div", { class: "actions view3d-controls" }, play, h("label", { class: "check-inline" }, "speed ", speed), slider, time),
    h("div", { class: "actions view3d-controls" }, ...presets, h("label", { class: "check-inline" }, follow, " follow the tool")),
    note,
  );

  // The strokes' directions as drawn (read back from their geometry), one per sample, for the tests.
  if (strokes) {
    const at = strokes.geometry.getAttribute("position");
    const dirs = [];
    for (let k = 0; k + 1 < at.count; k += 2) dirs.push(new THREE.Vector3().fromBufferAttribute(at, k + 1).sub(new THREE.Vector3().fromBufferAttribute(at, k)).normalize().toArray());
    node.dataset.requiredAxes = JSON.stringify(dirs);
  }

  let frames = 0;
  function render() {
    renderer.render(scene, camera);
    node.dataset.frames = String(++frames);
  }

  /** The arm at joint values q (a sample's, or between two while playing). */
  function pose(q) {
    const f = forward(chain, q);
    parts.forEach((g, p) => {
      g.matrix.copy(matrixOf(f.frames[p]));
      g.matrixWorldNeedsUpdate = true;
    });
    bones.forEach(([ball, rod], k) => {
      const a = v3(f.skeleton[k]);
      ball.position.copy(a);
      const b = k + 1 < f.skeleton.length ? v3(f.skeleton[k + 1]) : a;
      const len = a.distanceTo(b);
      rod.visible = len > 1e-9;
      if (rod.visible) {
        rod.position.copy(a.clone().add(b).multiplyScalar(0.5));
        rod.scale.set(1, len, 1);
        rod.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), b.clone().sub(a).normalize());
      }
    });
    toolArrow.position.copy(v3(f.tool));
    toolArrow.setDirection(v3(f.axis).normalize());
    return f;
  }

  /** Show sample i: the arm, its target, what fails there, and the closest pair of a cell job. */
  function show(i, q = samples[i].q) {
    const s = after.samples[i];
    const f = pose(q);
    const prevTool = current ? current.tool.clone() : null;
    current = { target: v3(s.target), tool: v3(f.tool) };
    marker.position.copy(current.target);
    wantedArrow.visible = !!wanted[i];
    if (wanted[i]) {
      wantedArrow.position.copy(current.target);
      wantedArrow.setDirection(wanted[i]);
    }
    const bad = (s.violations || []).length > 0;
    marker.material.color.setHex(bad ? COLOURS.bad : COLOURS.after);
    for (const [name, mat, colour] of linkMaterials) mat.color.setHex(bad ? COLOURS.bad : s.closest && (s.closest.link === name || s.closest.other === name) ? COLOURS.near : colour);
    for (const [name, [mat]] of obstacleMeshes) mat.color.setHex(s.closest?.other === name ? COLOURS.near : name && halfspaces.some((o) => o.name === name) ? COLOURS.floor : COLOURS.obstacle);
    const ends = s.closest_points;
    for (const o of [gap, ...gapEnds]) o.visible = !!ends;
    if (ends) {
      const at = gap.geometry.getAttribute("position");
      ends.forEach((p, k) => at.setXYZ(k, p[0], p[1], p[2]));
      at.needsUpdate = true;
      gapEnds.forEach((m, k) => m.position.copy(v3(ends[k])));
      // The segment as drawn (read back from its geometry), for the tests.
      node.dataset.closestPoints = JSON.stringify([0, 1].map((k) => new THREE.Vector3().fromBufferAttribute(at, k).toArray()));
    } else {
      delete node.dataset.closestPoints;
    }
    if (follow.checked && prevTool) {
      const d = current.tool.clone().sub(prevTool);
      camera.position.add(d);
      controls.target.add(d);
      controls.update();
    }
    const t = samples[i].t;
    time.textContent = `t = ${num(t, 3)} s · sample ${i + 1} of ${samples.length}`;
    const words = [];
    if (bad) words.push(`sample ${i + 1} fails: ${violationText(s.violations)}`);
    if (s.closest) words.push(`closest: ${s.closest.link} – ${s.closest.other}, ${num(s.closest.distance, 3)} m${Number.isFinite(cell.clearance) ? ` (clearance ${num(cell.clearance, 3)} m)` : ""}`);
    note.textContent = words.join(" · ");
    note.classList.toggle("bad", bad);
    node.dataset.sample = String(i);
    // The direction the arrow is drawn along (an ArrowHelper points along its own y), for the tests.
    if (wanted[i]) node.dataset.requiredShown = JSON.stringify(new THREE.Vector3(0, 1, 0).applyQuaternion(wantedArrow.quaternion).toArray());
    else delete node.dataset.requiredShown;
    render();
    for (const fn of listeners) fn(i, t);
  }
  const listeners = [];

  slider.addEventListener("input", () => {
    stop();
    show(Number(slider.value));
  });
  follow.addEventListener("change", () => {
    if (follow.checked && current) {
      const d = current.tool.clone().sub(controls.target);
      camera.position.add(d);
      controls.target.add(d);
      controls.update();
      render();
    }
  });
  controls.addEventListener("change", render);

  // Play in real time (the samples' own times), scaled by the speed; between samples the joints are
  // interpolated linearly, the slider shows the sample last passed.
  let playing = 0;
  let clock = 0;
  let last = 0;
  function stop() {
    if (playing) cancelAnimationFrame(playing);
    playing = 0;
    play.textContent = "Play";
  }
  function tick(now) {
    if (!node.isConnected) return stop();
    const dt = last ? (now - last) / 1000 : 0;
    last = now;
    clock += dt * Number(speed.value);
    const t1 = samples[samples.length - 1].t;
    if (clock >= t1) {
      slider.value = String(samples.length - 1);
      show(samples.length - 1);
      return stop();
    }
    let i = Number(slider.value);
    while (i + 1 < samples.length && samples[i + 1].t <= clock) i++;
    while (i > 0 && samples[i].t > clock) i--;
    const next = Math.min(i + 1, samples.length - 1);
    const w = next > i ? (clock - samples[i].t) / (samples[next].t - samples[i].t) : 0;
    slider.value = String(i);
    show(i, samples[i].q.map((v, k) => v + w * (samples[next].q[k] - v)));
    playing = requestAnimationFrame(tick);
  }
  play.addEventListener("click", () => {
    if (playing) return stop();
    let i = Number(slider.value);
    if (i >= samples.length - 1) i = 0;
    clock = samples[i].t;
    last = 0;
    play.textContent = "Pause";
    playing = requestAnimationFrame(tick);
  });

  // As wide as its card, and again whenever that changes (a phone turned, a window resized).
  let fitted = 0;
  const fit = () => {
    const w = Math.max(200, node.clientWidth || 640);
    // Only a new width: the canvas' own new height must not set off another round.
    if (w === fitted) return;
    fitted = w;
    const hgt = Math.round(Math.min(560, Math.max(260, w * 0.62)));
    renderer.setSize(w, hgt, false);
    camera.aspect = w / hgt;
    camera.updateProjectionMatrix();
    render();
  };
  new ResizeObserver(() => {
    if (canvas.isConnected) entry.attached = true;
    fit();
  }).observe(node);

  look([1.1, -1.6, 0.9]);
  show(0);
  return {
    node,
    /** Call fn(i, t) whenever the shown sample changes. */
    onSample: (fn) => listeners.push(fn),
    show: (i) => {
      slider.value = String(i);
      show(i);
    },
  };
}
