// The DOM side: the fleet table (rebuilt at most twice a second), the missions list,
// the events feed. Text goes in through textContent or escaped, never as markup.

import { STATES, namedVehicles, vehicleState } from "./view.js";

const LIVE = new Set(["pending", "preparing", "flying", "arrived", "aborting", "landing"]);
const EVENTS_KEPT = 300;
const LEVEL_NAMES = { 0: "?", 1: "debug", 2: "info", 3: "warning", 4: "error", 5: "fatal" };

export const isLive = state => LIVE.has(state);

function esc(s) {
  return String(s).replace(/[&<>"']/g, c => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}

export class FleetTable {
  constructor(model, { tbody, thead, count, filter }) {
    this.model = model; this.tbody = tbody; this.count = count; this.filter = filter;
    this.sortKey = "id"; this.sortDir = 1; this.dirty = true; this.lastBuild = 0;
    this.filterIds = "";
    thead.addEventListener("click", ev => {
      const th = ev.target.closest("th");
      if (!th) return;
      const key = th.dataset.key;
      this.sortDir = key === this.sortKey ? -this.sortDir : 1;
      this.sortKey = key;
      for (const h of thead.querySelectorAll("th")) h.removeAttribute("aria-sort");
      th.setAttribute("aria-sort", this.sortDir > 0 ? "ascending" : "descending");
      this.build();
    });
    filter.addEventListener("change", () => { model.missionFilter = filter.value; model.changed(); this.build(); });
    tbody.addEventListener("mouseover", ev => {
      const tr = ev.target.closest("tr");
      model.tableHover = tr ? Number(tr.dataset.id) : null; model.changed();
    });
    tbody.addEventListener("mouseleave", () => { model.tableHover = null; model.changed(); });
    setInterval(() => { if (this.dirty) this.build(); }, 500);
  }

  markDirty() { this.dirty = true; }

  // The filter's choices: every vehicle, or the vehicles of one live mission.
  missionsChanged(liveIds) {
    const key = liveIds.join(",");
    if (key === this.filterIds) return;
    this.filterIds = key;
    const keep = this.filter.value;
    this.filter.replaceChildren(new Option("every vehicle", ""), ...liveIds.map(id => new Option(`mission ${id}`, id)));
    this.filter.value = liveIds.includes(keep) ? keep : "";
    if (this.filter.value !== keep) { this.model.missionFilter = ""; this.model.changed(); }
  }

  build() {
    this.dirty = false;
    const m = this.model;
    if (!m.frame) return;
    let rows = m.frame.vehicles.map(v => ({ ...v, state: vehicleState(v, m.missionState(v.mission)) }));
    if (m.missionFilter) rows = rows.filter(v => v.mission === m.missionFilter);
    const k = this.sortKey, d = this.sortDir;
    rows.sort((a, b) => {
      const x = a[k], y = b[k];
      if (x === y) return a.id - b.id;
      if (x === null || x === undefined) return 1;
      if (y === null || y === undefined) return -1;
      return (x < y ? -1 : 1) * d;
    });
    const hl = m.highlighted();
    const html = rows.map(v => `<tr data-id="${v.id}"${hl.has(v.id) ? ' class="hl"' : ""}>` +
      `<td>${v.id}</td>` +
      `<td><span class="swatch" style="background:${STATES[v.state].colour}"></span>${esc(STATES[v.state].label)}</td>` +
      `<td>${esc(v.mode)}${v.autopilot === "px4" ? ' <small class="autopilot">PX4</small>' : ""}</td><td>${v.armed ? "armed" : "—"}</td><td>${v.ready ? "ready" : "not ready"}</td>` +
      `<td>${v.battery_pct ?? "—"}${batteryAlarm(v)}</td><td>${(100 * v.link_quality).toFixed(0)} %</td>` +
      `<td>${v.last_heard_s.toFixed(1)}</td><td>${esc(v.mission ?? "—")}</td></tr>`).join("");
    this.tbody.innerHTML = html;
    this.count.textContent = `(${rows.length} of ${m.frame.vehicles.length})`;
  }
}

/** The charge state beside the % once a battery failsafe level is reached (LOW, CRITICAL...). */
function batteryAlarm(v) {
  const state = v.battery_charge_state;
  return state && state !== "OK" ? ` <strong>${esc(state)}</strong>` : "";
}

export class MissionsList {
  constructor(model, list, onAbort) {
    this.model = model; this.list = list; this.key = "";
    list.addEventListener("click", ev => {
      const b = ev.target.closest("button[data-abort]");
      if (b) onAbort(b.dataset.abort);
    });
  }

  update(missions) {
    const key = JSON.stringify(missions.map(r => [r.id, r.state, r.reason, r.progress && r.progress.distance_to_goal_m && r.progress.distance_to_goal_m.toFixed(0)]));
    if (key === this.key) return;
    this.key = key;
    this.list.replaceChildren(...missions.map(r => {
      const li = document.createElement("li");
      li.dataset.id = r.id; li.dataset.state = r.state;
      const title = document.createElement("span");
      title.textContent = `${r.id}${r.name ? " · " + r.name : ""}`;
      const state = document.createElement("span");
      state.className = `state ${r.state}`; state.textContent = r.state;
      const detail = document.createElement("span");
      detail.className = "detail";
      const p = r.progress || {};
      const parts = [r.vehicles.length > 8 ? `${r.vehicles.length} vehicles` : `vehicles ${r.vehicles.join(", ") || "—"}`];
      if (p.distance_to_goal_m != null) parts.push(`${p.distance_to_goal_m.toFixed(1)} m to goal`);
      if (p.path_leg != null) parts.push(`leg ${p.path_leg + 1}/${p.path_legs} · ${p.cross_track_m.toFixed(1)} m off the path`);
      if (p.t_s != null) parts.push(`${p.t_s.toFixed(0)} s`);
      if (r.reason) parts.push(r.reason);
      detail.textContent = parts.join(" · ");
      li.append(title, state, detail);
      if (isLive(r.state) && r.state !== "aborting") {
        const b = document.createElement("button");
        b.type = "button"; b.className = "danger"; b.dataset.abort = r.id; b.textContent = "Abort…";
        b.setAttribute("aria-label", `Abort mission ${r.id}`);
        li.append(b);
      }
      return li;
    }));
  }
}

export class EventsFeed {
  constructor(model, list) {
    this.model = model; this.list = list;
    list.addEventListener("mouseover", ev => this._hover(ev.target.closest("li")));
    list.addEventListener("mouseleave", () => this._hover(null));
    list.addEventListener("click", ev => {
      const li = ev.target.closest("li.named");
      if (!li) return;
      const on = !li.classList.contains("pinned");
      for (const x of list.querySelectorAll("li.pinned")) x.classList.remove("pinned");
      model.pinned = on ? idsOf(li) : new Set();
      if (on) li.classList.add("pinned");
      model.changed();
    });
    list.addEventListener("keydown", ev => { if (ev.key === "Enter" || ev.key === " ") { ev.preventDefault(); ev.target.click(); } });
    list.addEventListener("focusin", ev => this._hover(ev.target.closest("li")));
  }

  _hover(li) {
    this.model.hover = li && li.classList.contains("named") ? idsOf(li) : new Set();
    this.model.changed();
  }

  add(events) {
    if (!events.length) return;
    const stick = this.list.scrollTop + this.list.clientHeight >= this.list.scrollHeight - 4;
    const frag = document.createDocumentFragment();
    for (const e of events) {
      const li = document.createElement("li");
      li.className = `lvl-${e.level}`;
      li.dataset.seq = e.seq;
      const ids = namedVehicles(e.message);
      if (ids.size) { li.classList.add("named"); li.dataset.vehicles = [...ids].join(","); li.tabIndex = 0; }
      const t = document.createElement("time");
      const d = new Date(e.t_ns / 1e6);
      t.dateTime = d.toISOString(); t.textContent = d.toLocaleTimeString([], { hour12: false });
      li.title = `${LEVEL_NAMES[e.level] || e.level}${e.mission ? " · mission " + e.mission : ""}`;
      li.append(t, document.createTextNode(`${e.mission ? "[" + e.mission + "] " : ""}${e.message}`));
      frag.append(li);
    }
    this.list.append(frag);
    while (this.list.childElementCount > EVENTS_KEPT) this.list.firstElementChild.remove();
    if (stick) this.list.scrollTop = this.list.scrollHeight;
  }
}

function idsOf(li) {
  return new Set((li.dataset.vehicles || "").split(",").filter(Boolean).map(Number));
}
