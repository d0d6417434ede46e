// The stereonav operator console: plain JavaScript and SVG, no build step, nothing loaded
// from elsewhere. State comes from REST once, then from the event stream (/api/v1/events);
// goals are merged by revision, so a late answer never overwrites a newer event.
"use strict";

const API = "/api/v1";
const TOKEN_KEY = "stereonav.token";  // sessionStorage: kept for this tab only
const SVG_NS = "http://www.w3.org/2000/svg";
const FINAL = new Set(["succeeded", "failed", "canceled"]);

const state = {
  nodes: new Map(),   // id -> {id, x_m, y_m}
  goals: new Map(),   // goal_id -> goal JSON (latest revision)
  robots: new Map(),  // robot_id -> robot JSON
  heightM: 15,        // the floor plan's extent along y (SVG y grows downwards)
  selected: null,     // robot commanded by a click on a node
  stream: null,
  lastEventId: null,
  retryTimer: null,
  cameraTimer: null,
  cameraGen: 0,
};

const $ = (sel) => document.querySelector(sel);

// --- the token ------------------------------------------------------------------------

function takeTokenFromHash() {
  const m = /(?:^#|&)token=([^&]*)/.exec(window.location.hash);
  if (m) {
    sessionStorage.setItem(TOKEN_KEY, decodeURIComponent(m[1]));
    history.replaceState(null, "", window.location.pathname + window.location.search);
  }
}

const token = () => sessionStorage.getItem(TOKEN_KEY);

function askForToken(message) {
  $("#token-form").hidden = false;
  $("#token-error").textContent = message || "";
  $("#token-input").focus();
}

$("#token-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const value = $("#token-input").value.trim();
  if (!value) return;
  sessionStorage.setItem(TOKEN_KEY, value);
  $("#token-form").hidden = true;
  start();
});

class Unauthorized extends Error {}

async function api(path, options = {}) {
  const headers = {"Accept": "application/json", ...(options.headers || {})};
  if (token()) headers["Authorization"] = `Bearer ${token()}`;
  if (options.body !== undefined) headers["Content-Type"] = "application/json";
  const r = await fetch(API + path, {...options, headers});
  if (r.status === 401 || r.status === 403) {
    askForToken(r.status === 401 ? "the API needs a token" : "this token may not do that");
    throw new Unauthorized(`${r.status}`);
  }
  const body = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(body.detail || `${r.status}`);
  return body;
}

// --- drawing --------------------------------------------------------------------------

function el(name, attrs, parent) {
  const e = document.createElementNS(SVG_NS, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

const sy = (y) => state.heightM - y;  // world y (north up) to SVG y (down)

function drawSegments(group, segments, cls) {
  for (const [x1, y1, x2, y2] of segments) {
    el("line", {x1, y1: sy(y1), x2, y2: sy(y2), class: cls}, group);
  }
}

function drawFloorplan(fp) {
  const [w, h] = fp.bounds_m;
  state.heightM = h;
  $("#map").setAttribute("viewBox", `-0.3 -0.3 ${w + 0.6} ${h + 0.6}`);
  const g = $("#floorplan");
  g.replaceChildren();
  drawSegments(g, fp.furniture, "furniture");
  drawSegments(g, fp.walls, "wall");
}

function drawMap(graph) {
  state.nodes = new Map(graph.nodes.map((n) => [n.id, n]));
  if (!$("#map").getAttribute("viewBox")) {  // no floor plan: frame the nodes
    const xs = graph.nodes.map((n) => n.x_m), ys = graph.nodes.map((n) => n.y_m);
    state.heightM = Math.max(...ys) + 1;
    const x0 = Math.min(...xs) - 1, y0 = sy(Math.max(...ys)) - 1;
    $("#map").setAttribute("viewBox", `${x0} ${y0} ${Math.max(...xs) - x0 + 1} ` +
                                      `${sy(Math.min(...ys)) - y0 + 1}`);
  }
  const edges = $("#edges"), nodes = $("#nodes");
  edges.replaceChildren();
  nodes.replaceChildren();
  for (const {a, b} of graph.edges) {
    const na = state.nodes.get(a), nb = state.nodes.get(b);
    el("line", {x1: na.x_m, y1: sy(na.y_m), x2: nb.x_m, y2: sy(nb.y_m), class: "edge"}, edges);
  }
  for (const n of graph.nodes) {
    const c = el("circle", {cx: n.x_m, cy: sy(n.y_m), r: 0.13, class: "node",
                            "data-node-id": n.id}, nodes);
    el("title", {}, c).textContent = `node ${n.id}`;
    c.addEventListener("click", () => sendTo(n.id));
    const t = el("text", {x: n.x_m + 0.16, y: sy(n.y_m) - 0.1, class: "node-label"}, nodes);
    t.textContent = n.id;
  }
  $("#map-summary").textContent =
    `${graph.nodes.length} nodes, ${graph.edges.length} edges`;
  $("#map-summary").dataset.nodeCount = graph.nodes.length;
}

function drawRobot(robot) {
  let g = document.querySelector(`#robots [data-robot-id="${CSS.escape(robot.robot_id)}"]`);
  if (!robot.pose) {
    if (g) g.remove();
    return;
  }
  if (!g) {
    g = el("g", {class: "robot", "data-robot-id": robot.robot_id}, $("#robots"));
    // a body and a nose: the nose points along the robot's heading (x forward)
    el("polygon", {points: "0.32,0 -0.2,0.2 -0.12,0 -0.2,-0.2", class: "robot-body"}, g);
    el("text", {x: 0.3, y: -0.3, class: "robot-label"}, g).textContent = robot.robot_id;
    el("title", {}, g);
  }
  const {x_m, y_m, theta_rad} = robot.pose;
  const deg = -theta_rad * 180 / Math.PI;  // CCW in the world, y flipped on screen
  g.querySelector("polygon").setAttribute("transform",
                                          `translate(${x_m} ${sy(y_m)}) rotate(${deg})`);
  g.querySelector("text").setAttribute("x", x_m + 0.3);
  g.querySelector("text").setAttribute("y", sy(y_m) - 0.3);
  g.querySelector("title").textContent =
    `${robot.robot_id}: ${robot.state}, node ${robot.current_node ?? "?"}`;
  g.dataset.state = robot.state;
  g.classList.toggle("selected", robot.robot_id === state.selected);
}

function drawPaths() {
  const g = $("#paths");
  g.replaceChildren();
  document.querySelectorAll(".node.target").forEach((n) => n.classList.remove("target"));
  for (const goal of state.goals.values()) {
    if (goal.state !== "active" || goal.path.length < 2) continue;
    const pts = goal.path.map((id) => state.nodes.get(id)).filter(Boolean)
      .map((n) => `${n.x_m},${sy(n.y_m)}`).join(" ");
    el("polyline", {points: pts, class: "path", "data-goal-id": goal.goal_id}, g);
    const target = document.querySelector(`.node[data-node-id="${goal.target_node}"]`);
    if (target) target.classList.add("target");
  }
}

// --- traffic control: who holds what, who waits for whom (GET /traffic, `traffic` events)

const HUES = [210, 30, 120, 280, 0, 170, 60, 330];  // one per robot, in the order first seen
const hues = new Map();

function hueOf(robotId) {
  if (!hues.has(robotId)) hues.set(robotId, HUES[hues.size % HUES.length]);
  return hues.get(robotId);
}

function drawTraffic(traffic) {
  const g = $("#reservations");
  g.replaceChildren();
  if (!traffic.enabled) return;
  const standsOn = new Map();  // robot -> the node its holding starts at (where it stands)
  for (const hold of traffic.holds) {
    const color = `hsl(${hueOf(hold.robot_id)} 70% 45%)`;
    const nodes = hold.nodes.map((id) => state.nodes.get(id)).filter(Boolean);
    if (nodes.length) standsOn.set(hold.robot_id, nodes[0]);
    if (nodes.length > 1) {
      el("polyline", {points: nodes.map((n) => `${n.x_m},${sy(n.y_m)}`).join(" "),
                      class: "held-edges", stroke: color,
                      "data-robot-id": hold.robot_id}, g);
    }
    for (const n of nodes) {
      const c = el("circle", {cx: n.x_m, cy: sy(n.y_m), r: 0.3, class: "held-node",
                              stroke: color, "data-robot-id": hold.robot_id,
                              "data-node-id": n.id}, g);
      el("title", {}, c).textContent = `node ${n.id}: held by ${hold.robot_id}`;
    }
  }
  for (const wait of traffic.waits) {
    const from = standsOn.get(wait.robot_id);
    for (const other of wait.waits_for) {
      const to = standsOn.get(other);
      if (!from || !to) continue;
      const line = el("line", {x1: from.x_m, y1: sy(from.y_m), x2: to.x_m, y2: sy(to.y_m),
                               class: "wait", "data-robot-id": wait.robot_id,
                               "data-waits-for": other}, g);
      el("title", {}, line).textContent = `${wait.robot_id} waits for ${other}`;
    }
  }
  $("#map").dataset.deadlock = traffic.deadlock.length ? traffic.deadlock.join(" ") : "";
}

// --- the goal list --------------------------------------------------------------------

function fmt(v, digits = 1) {
  return v === null || v === undefined ? "–" : Number(v).toFixed(digits);
}

function goalRow(goal) {
  let tr = document.querySelector(`#goals tr[data-goal-id="${CSS.escape(goal.goal_id)}"]`);
  if (!tr) {
    tr = document.createElement("tr");
    tr.dataset.goalId = goal.goal_id;
    for (const cls of ["id", "robot", "target", "state", "left", "eta", "residuals", "act"]) {
      const td = document.createElement("td");
      td.className = cls;
      tr.appendChild(td);
    }
    const button = document.createElement("button");
    button.textContent = "cancel";
    button.dataset.action = "cancel";
    button.addEventListener("click", () => cancel(goal.goal_id));
    tr.querySelector(".act").appendChild(button);
    $("#goals tbody").prepend(tr);  // newest first
  }
  return tr;
}

function drawGoal(goal) {
  const tr = goalRow(goal);
  tr.dataset.state = goal.state;
  tr.querySelector(".id").textContent = goal.goal_id.slice(0, 8);
  tr.querySelector(".id").title = goal.goal_id;
  tr.querySelector(".robot").textContent = goal.robot_id;
  tr.querySelector(".target").textContent = goal.target_node;
  tr.querySelector(".state").textContent = goal.error
    ? `${goal.state} (${goal.error.code})` : goal.state;
  tr.querySelector(".left").textContent = goal.nodes_remaining ?? "–";
  tr.querySelector(".eta").textContent = goal.eta_s === null ? "–" : `${fmt(goal.eta_s, 0)} s`;
  tr.querySelector(".residuals").textContent = goal.residuals
    .map((r) => `${r.node}: ${fmt(r.dx_cm)}, ${fmt(r.dy_cm)}; ${fmt(r.dtheta_deg, 2)}`)
    .join("\n");
  tr.querySelector(".residuals").style.whiteSpace = "pre";
  tr.querySelector("button").hidden = FINAL.has(goal.state);
}

function mergeGoal(goal) {
  const known = state.goals.get(goal.goal_id);
  if (known && known.revision >= goal.revision) return;  // a late or repeated revision
  state.goals.set(goal.goal_id, goal);
  drawGoal(goal);
  drawPaths();
}

function mergeRobot(robot) {
  state.robots.set(robot.robot_id, robot);
  const select = $("#robot-select");
  if (![...select.options].some((o) => o.value === robot.robot_id)) {
    select.add(new Option(robot.robot_id, robot.robot_id));
    if (!state.selected) state.selected = robot.robot_id;
    select.value = state.selected;
  }
  drawRobot(robot);
}

$("#robot-select").addEventListener("change", (ev) => {
  state.selected = ev.target.value;
  state.robots.forEach(drawRobot);
  showCamera();
});

// --- the selected robot's camera (sensor mode images) ---------------------------------

const CAMERA_PERIOD_MS = 1000;
const NO_CAMERA_PERIOD_MS = 5000;  // while the robot has no picture (sensor mode lines)

async function showCamera() {
  // the latest left image with its segments, drawn by the gateway (PNG); the pane stays
  // hidden while there is none (sensor mode lines, or nothing captured yet)
  clearTimeout(state.cameraTimer);
  const gen = ++state.cameraGen;  // a newer call (another robot chosen) takes over
  const robot = state.selected;
  let shown = false;
  if (robot) {
    try {
      const headers = token() ? {"Authorization": `Bearer ${token()}`} : {};
      const r = await fetch(`${API}/robots/${encodeURIComponent(robot)}/camera`, {headers});
      if (gen !== state.cameraGen) return;
      if (r.status === 200) {  // 204: no picture (sensor mode lines, nothing captured)
        const img = $("#camera");
        const old = img.src;
        const blob = await r.blob();
        if (gen !== state.cameraGen) return;
        img.src = URL.createObjectURL(blob);
        if (old.startsWith("blob:")) URL.revokeObjectURL(old);
        img.dataset.robot = robot;
        img.dataset.seq = r.headers.get("X-Stereonav-Seq") || "";
        const model = r.headers.get("X-Stereonav-Model");
        $("#camera-caption").textContent =
          `${robot}: left image, segments lifted by stereo in green, the others in orange` +
          (model ? `; ${model} where the last step placed it, in red` : "");
      }
      shown = r.status === 200;
    } catch (e) {
      shown = false;
    }
  }
  if (gen !== state.cameraGen) return;
  $("#camera-pane").hidden = !shown;
  state.cameraTimer = setTimeout(showCamera, shown ? CAMERA_PERIOD_MS : NO_CAMERA_PERIOD_MS);
}

// --- commands -------------------------------------------------------------------------

async function sendTo(nodeId) {
  if (!state.selected) {
    $("#goal-error").textContent = "no robot to send";
    return;
  }
  try {
    const goal = await api("/goals", {method: "POST",
      body: JSON.stringify({robot_id: state.selected, target_node: nodeId})});
    $("#goal-error").textContent = "";
    mergeGoal(goal);
  } catch (e) {
    if (!(e instanceof Unauthorized)) $("#goal-error").textContent = `not sent: ${e.message}`;
  }
}

async function cancel(goalId) {
  try {
    mergeGoal(await api(`/goals/${encodeURIComponent(goalId)}/cancel`, {method: "POST"}));
    $("#goal-error").textContent = "";
  } catch (e) {
    if (!(e instanceof Unauthorized)) $("#goal-error").textContent = `not canceled: ${e.message}`;
  }
}

// --- state and the live stream --------------------------------------------------------

async function refresh() {
  const [robots, goals] = await Promise.all([api("/robots"), api("/goals")]);
  robots.data.forEach(mergeRobot);
  goals.data.forEach(mergeGoal);
  // the reservations: 503 while the controller does not answer (the stream brings them)
  api("/traffic").then(drawTraffic).catch(() => {});
}

function streamLost() {
  $("#banner").hidden = false;
  $("#stream-state").dataset.state = "lost";
  $("#stream-state").textContent = "live updates lost";
}

function connect() {
  clearTimeout(state.retryTimer);
  if (state.stream) state.stream.close();
  const params = new URLSearchParams();
  if (token()) params.set("access_token", token());
  if (state.lastEventId) params.set("last_event_id", state.lastEventId);
  const es = new EventSource(`${API}/events${params.size ? "?" + params : ""}`);
  state.stream = es;
  const seen = (ev) => { if (ev.lastEventId) state.lastEventId = ev.lastEventId; };
  es.addEventListener("open", () => {
    $("#banner").hidden = true;
    $("#stream-state").dataset.state = "live";
    $("#stream-state").textContent = "live";
    refresh().catch(() => {});  // what happened while away (merged by revision)
  });
  es.addEventListener("goal", (ev) => { seen(ev); mergeGoal(JSON.parse(ev.data)); });
  es.addEventListener("robot", (ev) => { seen(ev); mergeRobot(JSON.parse(ev.data)); });
  es.addEventListener("traffic", (ev) => { seen(ev); drawTraffic(JSON.parse(ev.data)); });
  es.addEventListener("resync", (ev) => { seen(ev); refresh().catch(() => {}); });
  es.addEventListener("error", () => {
    streamLost();
    if (es.readyState === EventSource.CLOSED) {  // the browser gave up: try again ourselves
      state.retryTimer = setTimeout(connect, 2000);
    }
  });
}

async function start() {
  try {
    const fp = await api("/map/floorplan").catch((e) => {
      if (e instanceof Unauthorized) throw e;
      return null;  // a map without a floor plan: nodes and edges alone
    });
    if (fp) drawFloorplan(fp);
    drawMap(await api("/map"));
    await refresh();
    connect();
    showCamera();
  } catch (e) {
    if (!(e instanceof Unauthorized)) {
      $("#map-summary").textContent = `the gateway did not answer: ${e.message}`;
      setTimeout(start, 3000);
    }
  }
}

takeTokenFromHash();
start();
