// The console's wiring: token, live stream, map, fleet table, missions, events.
// No build step: plain ES modules served by the API itself (same origin, offline).

import { api, AuthError, getToken, LiveStream, setToken } from "./stream.js";
import { MapView } from "./map.js";
import { EventsFeed, FleetTable, MissionsList, isLive } from "./panels.js";
import { STATES } from "./view.js";

const $ = id => document.getElementById(id);

// What every part reads: the last frame, vehicles by id, the missions' states, what is
// highlighted. `changed()` asks the map and the table to redraw.
const model = {
  frame: null, byId: new Map(), missionStates: new Map(), missionFilter: "", pick: null, pathPoints: [],
  hover: new Set(), pinned: new Set(), tableHover: null,
  missionState(id) { return id ? this.missionStates.get(id) : undefined; },
  highlighted() {
    const s = new Set([...this.hover, ...this.pinned]);
    if (this.tableHover !== null) s.add(this.tableHover);
    return s;
  },
  changed() { map.markDirty(); table.markDirty(); },
};

const map = new MapView($("map"), $("cursor-readout"), model);
const table = new FleetTable(model, { tbody: $("fleet-rows"), thead: document.querySelector("#fleet-table thead"), count: $("fleet-count"), filter: $("fleet-filter") });
const missions = new MissionsList(model, $("missions"), askAbort);
const events = new EventsFeed(model, $("events"));
let presets = [];

$("legend").replaceChildren(
  ...Object.values(STATES).map(s => legendItem(s.colour, s.label)),
  legendItem("#ffd38a", "command (2 s ahead)", true),
  legendItem("rgba(78,161,255,.6)", "in communication range", true),
  legendItem("#46c26b", "goal"),
  legendItem("#f5a524", "obstacle"),
  legendItem("#e5484d", "geofence", true),
);

function legendItem(colour, label, line = false) {
  const li = document.createElement("li");
  const i = document.createElement("i");
  i.style.background = colour; if (line) i.className = "line";
  li.append(i, document.createTextNode(label));
  return li;
}

// ------------------------------------------------------------------ status and banners

function banner(kind, text) {
  const b = $("banner");
  if (!text) { b.hidden = true; b.textContent = ""; b.dataset.kind = ""; return; }
  b.hidden = false; b.textContent = text; b.className = `banner ${kind}`; b.dataset.kind = kind;
}

function linkStatus(kind, text) {
  const s = $("link-status");
  s.textContent = text; s.className = `status ${kind === "live" ? "live" : kind === "connecting" ? "" : "down"}`;
  s.dataset.kind = kind;
}

// ------------------------------------------------------------------ the live stream

const stream = new LiveStream({
  rateHz: 10,
  onFrame(frame) {
    lastFrameAt = performance.now();
    model.frame = frame;
    model.byId = new Map(frame.vehicles.map(v => [v.id, v]));
    model.missionStates = new Map(frame.missions.map(m => [m.id, m.state]));
    map.update(frame.vehicles);
    table.markDirty();
    missions.update(frame.missions);
    events.add(frame.events);
    table.missionsChanged(frame.missions.filter(m => isLive(m.state)).map(m => m.id));
  },
  onState(kind, text) {
    linkStatus(kind, kind === "live" ? "live" : kind === "connecting" ? "connecting…" : kind === "auth" ? "token refused" : "offline");
    if (kind === "live") banner(null);
    else if (kind === "auth") needToken(text);
    else if (kind !== "connecting") banner(kind, text);
  },
});

// The service sends a frame per fleet snapshot (10 Hz); none for a while while the
// stream stays open means the ground station's loop itself is stuck: say how stale.
let lastFrameAt = null;
setInterval(() => {
  const age = lastFrameAt === null ? 0 : (performance.now() - lastFrameAt) / 1000;
  $("frame-age").textContent = age > 2 ? `no new data for ${age.toFixed(0)} s` : "";
}, 1000);

// ------------------------------------------------------------------ the token

function needToken(message, { refused = true } = {}) {
  stream.stop();
  setToken("");
  if (refused) banner("auth", message); else banner(null);
  $("token-message").textContent = message;
  const d = $("token-dialog");
  if (!d.open) d.showModal();
  $("token-input").focus();
}

$("token-form").addEventListener("submit", ev => {
  ev.preventDefault();
  const value = $("token-input").value.trim();
  if (!value) return;
  setToken(value);
  $("token-input").value = "";
  $("token-dialog").close();
  banner(null);
  connect();
});
$("change-token").addEventListener("click", () => needToken("Enter the API token.", { refused: false }));
$("fit-view").addEventListener("click", () => map.fit());

// Map tiles: a per-browser choice (localStorage), off unless the operator sets a URL.
const TILES_KEY = "swarm-gcs.tiles";
map.setTileUrl(localStorage.getItem(TILES_KEY) || "");
$("map-tiles").addEventListener("click", () => {
  $("tiles-input").value = map.tileUrl;
  $("tiles-dialog").showModal();
});
$("tiles-dialog").addEventListener("close", () => {
  const d = $("tiles-dialog");
  const url = d.returnValue === "save" ? $("tiles-input").value.trim() : d.returnValue === "off" ? "" : null;
  if (url === null) return;
  if (url) localStorage.setItem(TILES_KEY, url); else localStorage.removeItem(TILES_KEY);
  map.setTileUrl(url);
});

async function connect() {
  try {
    presets = await api("/console/presets");
  } catch (e) {
    if (e instanceof AuthError) {
      return getToken()
        ? needToken("The service refused the token (401): enter it again.")
        : needToken("This service needs its API token.", { refused: false });
    }
    banner("down", `Cannot reach the ground station (${e.message}). Reload to try again.`);
    return;
  }
  fillPresets();
  stream.start();
}

function fillPresets() {
  const sel = $("preset");
  sel.replaceChildren(...presets.map(p => new Option(`${p.name} — ${p.description.split(":")[0]}`, p.name)));
  const preferred = presets.find(p => p.name === "case2");
  if (preferred) sel.value = preferred.name;
}

// ------------------------------------------------------------------ start and abort

map.onPick = (e, n) => {
  // A path: each click adds a waypoint (the last one is the goal fields); else one goal.
  if ($("path-mode").checked) model.pathPoints.push({ e, n });
  else model.pathPoints = [{ e, n }];
  showPath();
  model.pick = { e, n };
  $("goal-north").value = n.toFixed(1);
  $("goal-east").value = e.toFixed(1);
  const f = $("start-form");
  if (f.hidden) {
    const p = presets.find(x => x.name === $("preset").value);
    if (p) $("goal-alt").value = p.goal.alt_m;
  }
  f.hidden = false; $("start-error").hidden = true;
  map.markDirty();
};

for (const id of ["goal-north", "goal-east"]) $(id).addEventListener("input", () => {
  const n = Number($("goal-north").value), e = Number($("goal-east").value);
  if (Number.isFinite(n) && Number.isFinite(e)) {
    model.pick = { e, n };
    if (model.pathPoints.length) model.pathPoints[model.pathPoints.length - 1] = { e, n };
    map.markDirty();
  }
});

function showPath() {
  const k = model.pathPoints.length;
  $("path-count").textContent = $("path-mode").checked ? `${k} waypoint${k === 1 ? "" : "s"}` : "";
}
$("path-mode").addEventListener("change", () => {
  model.pathPoints = model.pick ? [model.pick] : []; showPath(); map.markDirty();
});
$("path-clear").addEventListener("click", () => {
  model.pathPoints = []; model.pick = null; showPath(); map.markDirty();
});

function closeStart() { $("start-form").hidden = true; model.pick = null; model.pathPoints = []; showPath(); map.markDirty(); }
$("start-cancel").addEventListener("click", closeStart);

$("start-form").addEventListener("submit", async ev => {
  ev.preventDefault();
  const preset = presets.find(p => p.name === $("preset").value);
  const alt = Number($("goal-alt").value);
  const goal = { north_m: Number($("goal-north").value), east_m: Number($("goal-east").value), alt_m: alt };
  const body = {
    altitude_m: Number($("takeoff-alt").value),
    on_arrival: $("on-arrival").value,
    name: $("mission-name").value.trim() || (preset ? preset.name : ""),
  };
  if ($("path-mode").checked && model.pathPoints.length) {
    // the clicked waypoints, the last one as the goal fields say (they may have been typed)
    const points = model.pathPoints.slice(0, -1).map(p => ({ north_m: p.n, east_m: p.e, alt_m: alt }));
    body.path = [...points, goal];
  } else body.goal = goal;
  const vehicles = parseIds($("mission-vehicles").value);
  if (vehicles.length) body.vehicles = vehicles;
  if (preset) {
    body.params = preset.params;
    if ($("preset-obstacles").checked) body.obstacles = preset.obstacles;
  }
  const button = $("start-submit");
  button.disabled = true;
  try {
    await api("/missions", { method: "POST", body });
    closeStart();
  } catch (e) {
    if (e instanceof AuthError) return needToken("The service refused the token (401): enter it again.");
    const err = $("start-error");
    err.textContent = `Not started: ${e.message}`; err.hidden = false;
  } finally {
    button.disabled = false;
  }
});

// "1-3, 7" -> [1, 2, 3, 7] (the form's pattern has checked the shape).
function parseIds(text) {
  const ids = [];
  for (const part of text.split(",").map(p => p.trim()).filter(Boolean)) {
    const [a, b] = part.split("-").map(x => Number(x.trim()));
    for (let i = a; i <= (b ?? a) && ids.length < 1000; i++) ids.push(i);
  }
  return ids;
}

function askAbort(id) {
  const d = $("abort-dialog");
  const row = model.frame && model.frame.missions.find(m => m.id === id);
  $("abort-message").textContent = `Mission ${id}${row && row.name ? " (" + row.name + ")" : ""}: its vehicles brake, hold, then land where they are.`;
  d.returnValue = "";
  d.onclose = async () => {
    if (d.returnValue !== "abort") return;
    try { await api(`/missions/${encodeURIComponent(id)}/abort`, { method: "POST" }); }
    catch (e) {
      if (e instanceof AuthError) return needToken("The service refused the token (401): enter it again.");
      banner("error", `Abort of ${id} failed: ${e.message}`);
    }
  };
  d.showModal();
}

// ------------------------------------------------------------------ for tests and benchmarks

window.__console = {
  model, map, stream,
  get drawn() { return map.drawn; },
  get drawnFrame() { return map.drawnFrame; },
  get view() { return map.view; },
  enuToScreen(e, n) { return map.view.toScreen(e, n); },
  screenToEnu(x, y) { return map.view.toEnu(x, y); },
  stats() { return { draws: map.draws, drawMs: map.drawMs.slice(), frames: stream.frames }; },
};

connect();
