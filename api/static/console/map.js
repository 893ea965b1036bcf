// The top view: one canvas, drawn in requestAnimationFrame only when the data or the
// view changed. Everything of a kind goes in one path (links, trails, arrows, each
// state's markers), so 250 vehicles cost a handful of strokes, not 250 DOM nodes.

import {
  View, STATES, enuToLatLon, formatMetres, latLonToEnu, niceLength, tileCorner, tileOf, tileZoom, vehicleState,
} from "./view.js";

const TRAIL_POINTS = 50;            // 5 s at 10 Hz
const ARROW_S = 2.0;                // a command arrow reaches where it takes the vehicle in 2 s
const MARKER_PX = 8;
const TILES_KEPT = 256;
const TILES_PER_DRAW = 64;

export class MapView {
  constructor(canvas, readout, model) {
    this.canvas = canvas; this.readout = readout; this.model = model;
    this.ctx = canvas.getContext("2d");
    this.view = new View();
    this.dirty = true; this.fitted = false;
    this.drawn = {};                // id -> {x, y}, CSS px from the canvas's top-left (for tests)
    this.draws = 0; this.drawMs = []; this.onPick = null;
    this.trails = new Map();        // id -> {e: Float32Array, n: Float32Array, len, head}
    this.tileUrl = "";              // "" (the default): no map tiles, nothing fetched
    this.tiles = new Map();         // url -> Image
    this._bind();
    this._resize();
    new ResizeObserver(() => this._resize()).observe(canvas);
    const loop = () => { requestAnimationFrame(loop); if (this.dirty) this.draw(); };
    requestAnimationFrame(loop);
  }

  markDirty() { this.dirty = true; }

  // An optional background of map tiles from a URL template with {z}, {x} and {y}
  // (an offline tile server on the ground station, say); "" turns it off.
  setTileUrl(url) { this.tileUrl = url; this.tiles.clear(); this.dirty = true; }

  // A new frame: extend the trails, fit the view once the fleet first shows.
  update(vehicles) {
    const seen = new Set();
    for (const v of vehicles) {
      const p = v.position_enu_m;
      if (!p) continue;
      seen.add(v.id);
      let t = this.trails.get(v.id);
      if (!t) { t = { e: new Float32Array(TRAIL_POINTS), n: new Float32Array(TRAIL_POINTS), len: 0, head: 0 }; this.trails.set(v.id, t); }
      t.e[t.head] = p[0]; t.n[t.head] = p[1];
      t.head = (t.head + 1) % TRAIL_POINTS; t.len = Math.min(t.len + 1, TRAIL_POINTS);
    }
    for (const id of this.trails.keys()) if (!seen.has(id)) this.trails.delete(id);
    if (!this.fitted && seen.size) { this.fit(); this.fitted = true; }
    this.dirty = true;
  }

  fit() {
    const vs = this.model.frame ? this.model.frame.vehicles.filter(v => v.position_enu_m) : [];
    let box = [-30, -30, 30, 30];
    if (vs.length) {
      box = [Infinity, Infinity, -Infinity, -Infinity];
      for (const v of vs) {
        const [e, n] = v.position_enu_m;
        box = [Math.min(box[0], e), Math.min(box[1], n), Math.max(box[2], e), Math.max(box[3], n)];
      }
      for (const o of this.model.frame.overlays) if (o.goal_enu_m) {
        const [e, n] = o.goal_enu_m;
        box = [Math.min(box[0], e), Math.min(box[1], n), Math.max(box[2], e), Math.max(box[3], n)];
      }
    }
    this.view.fit(box);
    this.dirty = true;
  }

  _resize() {
    const r = this.canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    this.canvas.width = Math.max(1, Math.round(r.width * dpr));
    this.canvas.height = Math.max(1, Math.round(r.height * dpr));
    this.view.w = r.width; this.view.h = r.height;
    this.dpr = dpr; this.dirty = true;
  }

  _bind() {
    const c = this.canvas;
    let down = null;
    c.addEventListener("pointerdown", ev => { down = { x: ev.offsetX, y: ev.offsetY, moved: false }; c.setPointerCapture(ev.pointerId); });
    c.addEventListener("pointermove", ev => {
      if (down && (down.moved || Math.hypot(ev.offsetX - down.x, ev.offsetY - down.y) > 4)) {
        if (!down.moved) { down.moved = true; down.lx = down.x; down.ly = down.y; }
        this.view.panBy(ev.offsetX - down.lx, ev.offsetY - down.ly);
        down.lx = ev.offsetX; down.ly = ev.offsetY; this.dirty = true;
      }
      this._readout(ev.offsetX, ev.offsetY);
    });
    c.addEventListener("pointerup", ev => {
      if (down && !down.moved && this.onPick) {
        const p = this.view.toEnu(ev.offsetX, ev.offsetY);
        this.onPick(p.e, p.n);
      }
      down = null;
    });
    c.addEventListener("pointercancel", () => { down = null; });
    c.addEventListener("wheel", ev => {
      ev.preventDefault();
      this.view.zoomAt(ev.offsetX, ev.offsetY, Math.exp(-ev.deltaY * 0.0015));
      this.dirty = true; this._readout(ev.offsetX, ev.offsetY);
    }, { passive: false });
    c.addEventListener("keydown", ev => {
      const step = 40, v = this.view;
      const keys = {
        ArrowLeft: () => v.panBy(step, 0), ArrowRight: () => v.panBy(-step, 0),
        ArrowUp: () => v.panBy(0, step), ArrowDown: () => v.panBy(0, -step),
        "+": () => v.zoomAt(v.w / 2, v.h / 2, 1.25), "=": () => v.zoomAt(v.w / 2, v.h / 2, 1.25),
        "-": () => v.zoomAt(v.w / 2, v.h / 2, 0.8), f: () => this.fit(), F: () => this.fit(),
        Enter: () => { if (this.onPick) { const p = v.toEnu(v.w / 2, v.h / 2); this.onPick(p.e, p.n); } },
      };
      if (keys[ev.key]) { ev.preventDefault(); keys[ev.key](); this.dirty = true; }
    });
  }

  _readout(x, y) {
    const p = this.view.toEnu(x, y);
    const home = this.model.frame && this.model.frame.home;
    let text = `N ${p.n.toFixed(1)} m  E ${p.e.toFixed(1)} m`;
    if (home) {
      const g = enuToLatLon(home, p.e, p.n);
      text = `${g.lat.toFixed(6)}°, ${g.lon.toFixed(6)}°   ` + text;
    }
    this.readout.textContent = text;
  }

  draw() {
    const t0 = performance.now();
    this.dirty = false;
    const { ctx, view: v } = this;
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.fillStyle = "#0b1016"; ctx.fillRect(0, 0, v.w, v.h);
    const frame = this.model.frame;
    if (this.tileUrl && frame && frame.home) this._tiles(frame.home);
    this._grid();
    const drawn = {};
    if (frame) {
      this._geofence(frame.geofence);
      this._home();
      const sel = this.model.missionFilter;
      const overlays = sel ? frame.overlays.filter(o => o.id === sel) : frame.overlays;
      for (const o of overlays) this._obstacles(o.obstacles || []);
      this._links(overlays, frame);
      this._trails();
      for (const o of overlays) this._path(o);
      for (const o of overlays) this._goal(o);
      this._arrows(overlays, frame);
      this._vehicles(frame.vehicles, drawn);
    }
    if (this.model.pick) this._pick(this.model.pick);
    this._scaleBar(); this._north();
    this.drawn = drawn;
    this.drawnFrame = frame;        // the frame those markers came from (a newer may be waiting)
    this.draws += 1;
    const ms = performance.now() - t0;
    this.drawMs.push(ms); if (this.drawMs.length > 600) this.drawMs.shift();
  }

  _tiles(home) {
    const { ctx, view: v } = this;
    const nw = v.toEnu(0, 0), se = v.toEnu(v.w, v.h);
    const a = enuToLatLon(home, nw.e, nw.n), b = enuToLatLon(home, se.e, se.n);
    const z = tileZoom(home.lat_deg, 1 / v.scale);
    const t0 = tileOf(a.lat, a.lon, z), t1 = tileOf(b.lat, b.lon, z);
    if ((t1.x - t0.x + 1) * (t1.y - t0.y + 1) > TILES_PER_DRAW) return;
    for (let x = t0.x; x <= t1.x; x++) for (let y = t0.y; y <= t1.y; y++) {
      const url = this.tileUrl.replace("{z}", z).replace("{x}", x).replace("{y}", y);
      let img = this.tiles.get(url);
      if (!img) {
        if (this.tiles.size >= TILES_KEPT) this.tiles.delete(this.tiles.keys().next().value);
        img = new Image();
        img.onload = () => { this.dirty = true; };
        img.src = url;
        this.tiles.set(url, img);
      }
      if (!img.complete || !img.naturalWidth) continue;
      const c0 = tileCorner(x, y, z), c1 = tileCorner(x + 1, y + 1, z);
      const p = latLonToEnu(home, c0.lat, c0.lon), q = latLonToEnu(home, c1.lat, c1.lon);
      const s0 = v.toScreen(p.e, p.n), s1 = v.toScreen(q.e, q.n);
      ctx.globalAlpha = 0.55;
      ctx.drawImage(img, s0.x, s0.y, s1.x - s0.x, s1.y - s0.y);
      ctx.globalAlpha = 1;
    }
  }

  _grid() {
    const { ctx, view: v } = this;
    const step = niceLength(v.scale, 90);
    const a = v.toEnu(0, v.h), b = v.toEnu(v.w, 0);
    if ((b.e - a.e) / step > 200) return;
    ctx.strokeStyle = "#161f2a"; ctx.lineWidth = 1; ctx.beginPath();
    for (let e = Math.ceil(a.e / step) * step; e <= b.e; e += step) { const x = v.toScreen(e, 0).x; ctx.moveTo(x, 0); ctx.lineTo(x, v.h); }
    for (let n = Math.ceil(a.n / step) * step; n <= b.n; n += step) { const y = v.toScreen(0, n).y; ctx.moveTo(0, y); ctx.lineTo(v.w, y); }
    ctx.stroke();
  }

  _geofence(g) {
    // The fence as the service enforces it: inclusion zones (and the circle about home)
    // dashed red, exclusion zones filled; ENU metres from home.
    if (!g) return;
    const { ctx, view: v } = this;
    ctx.save(); ctx.lineWidth = 1.5;
    for (const z of g.zones || []) {
      ctx.beginPath();
      if (z.circle_en_m) {
        const [e, n, r] = z.circle_en_m, c = v.toScreen(e, n);
        ctx.arc(c.x, c.y, r * v.scale, 0, 2 * Math.PI);
      } else {
        z.polygon_en_m.forEach(([e, n], k) => { const p = v.toScreen(e, n); if (k) ctx.lineTo(p.x, p.y); else ctx.moveTo(p.x, p.y); });
        ctx.closePath();
      }
      if (z.inclusion) { ctx.setLineDash([8, 6]); ctx.strokeStyle = "#e5484d"; ctx.stroke(); }
      else { ctx.setLineDash([]); ctx.fillStyle = "rgba(229, 72, 77, 0.18)"; ctx.strokeStyle = "#e5484d"; ctx.fill(); ctx.stroke(); }
    }
    ctx.restore();
  }

  _home() {
    const { ctx, view: v } = this;
    const o = v.toScreen(0, 0);
    ctx.strokeStyle = "#dde5ee"; ctx.lineWidth = 1.5; ctx.beginPath();
    ctx.moveTo(o.x - 7, o.y + 5); ctx.lineTo(o.x - 7, o.y - 2); ctx.lineTo(o.x, o.y - 8); ctx.lineTo(o.x + 7, o.y - 2); ctx.lineTo(o.x + 7, o.y + 5); ctx.closePath();
    ctx.stroke();
    ctx.fillStyle = "#8897a8"; ctx.font = "11px system-ui, sans-serif"; ctx.fillText("home", o.x + 10, o.y + 4);
  }

  _obstacles(obstacles) {
    const { ctx, view: v } = this;
    ctx.fillStyle = "rgba(245, 165, 36, 0.25)"; ctx.strokeStyle = "#f5a524"; ctx.lineWidth = 1.2;
    for (const ob of obstacles) {
      ctx.beginPath();
      if (ob.shape === "box") {
        const a = v.toScreen(ob.min_enu_m[0], ob.max_enu_m[1]), b = v.toScreen(ob.max_enu_m[0], ob.min_enu_m[1]);
        ctx.rect(a.x, a.y, b.x - a.x, b.y - a.y);
      } else {
        const c = ob.shape === "cylinder" ? ob.centre_en_m : ob.centre_enu_m;
        const p = v.toScreen(c[0], c[1]);
        const r = ob.radius_m * v.scale;
        if (r < 3) { ctx.moveTo(p.x - 5, p.y - 5); ctx.lineTo(p.x + 5, p.y + 5); ctx.moveTo(p.x + 5, p.y - 5); ctx.lineTo(p.x - 5, p.y + 5); ctx.stroke(); continue; }
        ctx.arc(p.x, p.y, r, 0, 2 * Math.PI);
      }
      ctx.fill(); ctx.stroke();
    }
  }

  _links(overlays, frame) {
    const { ctx, view: v } = this;
    const byId = this.model.byId;
    ctx.strokeStyle = "rgba(78, 161, 255, 0.35)"; ctx.lineWidth = 1; ctx.beginPath();
    for (const o of overlays) {
      if (!o.links) continue;
      for (const [a, b] of o.links) {
        const va = byId.get(a), vb = byId.get(b);
        if (!va || !vb || !va.position_enu_m || !vb.position_enu_m) continue;
        const p = v.toScreen(va.position_enu_m[0], va.position_enu_m[1]), q = v.toScreen(vb.position_enu_m[0], vb.position_enu_m[1]);
        ctx.moveTo(p.x, p.y); ctx.lineTo(q.x, q.y);
      }
    }
    ctx.stroke();
  }

  _trails() {
    const { ctx, view: v } = this;
    ctx.strokeStyle = "rgba(221, 229, 238, 0.28)"; ctx.lineWidth = 1; ctx.beginPath();
    for (const t of this.trails.values()) {
      if (t.len < 2) continue;
      const start = (t.head - t.len + TRAIL_POINTS) % TRAIL_POINTS;
      for (let k = 0; k < t.len; k++) {
        const i = (start + k) % TRAIL_POINTS;
        const x = v.w / 2 + (t.e[i] - v.ce) * v.scale, y = v.h / 2 - (t.n[i] - v.cn) * v.scale;
        if (k === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
      }
    }
    ctx.stroke();
  }

  _path(o) {
    // A path mission: the rounded path its reference flies, and the reference now.
    const { ctx, view: v } = this;
    if (o.path_enu_m && o.path_enu_m.length > 1) {
      ctx.save(); ctx.strokeStyle = "rgba(26, 153, 230, 0.85)"; ctx.lineWidth = 2; ctx.beginPath();
      o.path_enu_m.forEach(([e, n], k) => { const p = v.toScreen(e, n); if (k) ctx.lineTo(p.x, p.y); else ctx.moveTo(p.x, p.y); });
      ctx.stroke(); ctx.restore();
    }
    if (o.reference_enu_m) {
      const r = v.toScreen(o.reference_enu_m[0], o.reference_enu_m[1]);
      ctx.fillStyle = "#1a99e6"; ctx.beginPath(); ctx.arc(r.x, r.y, 4, 0, 2 * Math.PI); ctx.fill();
    }
  }

  _goal(o) {
    const { ctx, view: v } = this;
    if (o.goal_enu_m) {
      const g = v.toScreen(o.goal_enu_m[0], o.goal_enu_m[1]);
      if (o.centre_enu_m) {
        const c = v.toScreen(o.centre_enu_m[0], o.centre_enu_m[1]);
        ctx.save(); ctx.setLineDash([3, 5]); ctx.strokeStyle = "rgba(70, 194, 107, 0.6)"; ctx.beginPath();
        ctx.moveTo(c.x, c.y); ctx.lineTo(g.x, g.y); ctx.stroke(); ctx.restore();
      }
      ctx.strokeStyle = "#46c26b"; ctx.lineWidth = 2; ctx.beginPath();
      ctx.arc(g.x, g.y, 9, 0, 2 * Math.PI); ctx.moveTo(g.x + 4, g.y); ctx.arc(g.x, g.y, 4, 0, 2 * Math.PI); ctx.stroke();
      ctx.fillStyle = "#46c26b"; ctx.font = "11px system-ui, sans-serif";
      ctx.fillText(`goal ${o.name || o.id}`, g.x + 12, g.y - 8);
    }
    if (o.centre_enu_m) {
      const c = v.toScreen(o.centre_enu_m[0], o.centre_enu_m[1]);
      ctx.strokeStyle = "#ffd38a"; ctx.lineWidth = 1.5; ctx.beginPath();
      ctx.moveTo(c.x - 7, c.y); ctx.lineTo(c.x + 7, c.y); ctx.moveTo(c.x, c.y - 7); ctx.lineTo(c.x, c.y + 7); ctx.stroke();
    }
  }

  _arrows(overlays, frame) {
    const { ctx, view: v } = this;
    const byId = this.model.byId;
    ctx.strokeStyle = "#ffd38a"; ctx.lineWidth = 1.3; ctx.beginPath();
    for (const o of overlays) {
      for (const id in o.commands) {
        const veh = byId.get(Number(id));
        if (!veh || !veh.position_enu_m) continue;
        const c = o.commands[id];
        const p = v.toScreen(veh.position_enu_m[0], veh.position_enu_m[1]);
        const dx = c[0] * ARROW_S * v.scale, dy = -c[1] * ARROW_S * v.scale;
        const len = Math.hypot(dx, dy);
        if (len < 2) continue;
        const x = p.x + dx, y = p.y + dy, ux = dx / len, uy = dy / len, h = Math.min(6, len / 2);
        ctx.moveTo(p.x, p.y); ctx.lineTo(x, y);
        ctx.moveTo(x, y); ctx.lineTo(x - h * (ux - 0.5 * uy), y - h * (uy + 0.5 * ux));
        ctx.moveTo(x, y); ctx.lineTo(x - h * (ux + 0.5 * uy), y - h * (uy - 0.5 * ux));
      }
    }
    ctx.stroke();
  }

  _vehicles(vehicles, drawn) {
    const { ctx, view: v } = this;
    const model = this.model;
    const groups = {};
    const marked = model.highlighted();
    const rings = [];
    const labels = vehicles.length <= 12 || v.scale >= 3; // else they would overlap
    for (const veh of vehicles) {
      const p = veh.position_enu_m;
      if (!p) continue;
      if (model.missionFilter && veh.mission !== model.missionFilter) continue;
      const x = v.w / 2 + (p[0] - v.ce) * v.scale, y = v.h / 2 - (p[1] - v.cn) * v.scale;
      drawn[veh.id] = { x, y };
      const st = vehicleState(veh, model.missionState(veh.mission));
      (groups[st] ||= []).push(veh, x, y);
      if (marked.has(veh.id)) rings.push(x, y);
    }
    for (const st in groups) {
      const g = groups[st];
      ctx.fillStyle = STATES[st].colour; ctx.strokeStyle = "#0b1016"; ctx.lineWidth = 1;
      ctx.beginPath();
      for (let k = 0; k < g.length; k += 3) {
        const veh = g[k], x = g[k + 1], y = g[k + 2];
        let hdg = veh.heading_deg;
        if (hdg === null || hdg === undefined) {
          const vel = veh.velocity_enu_mps;
          if (vel && Math.hypot(vel[0], vel[1]) > 0.3) hdg = Math.atan2(vel[0], vel[1]) * 180 / Math.PI;
        }
        if (hdg === null || hdg === undefined) { ctx.moveTo(x + 5, y); ctx.arc(x, y, 5, 0, 2 * Math.PI); continue; }
        const a = hdg * Math.PI / 180, s = Math.sin(a), c = Math.cos(a), r = MARKER_PX;
        // nose at r ahead, two tail corners at 0.6 r behind and to the sides
        ctx.moveTo(x + s * r, y - c * r);
        ctx.lineTo(x - s * 0.6 * r + c * 0.6 * r, y + c * 0.6 * r + s * 0.6 * r);
        ctx.lineTo(x - s * 0.25 * r, y + c * 0.25 * r);
        ctx.lineTo(x - s * 0.6 * r - c * 0.6 * r, y + c * 0.6 * r - s * 0.6 * r);
        ctx.closePath();
      }
      ctx.fill(); ctx.stroke();
    }
    if (rings.length) {
      ctx.strokeStyle = "#d4ff3a"; ctx.lineWidth = 2.5; ctx.beginPath();
      for (let k = 0; k < rings.length; k += 2) { ctx.moveTo(rings[k] + 14, rings[k + 1]); ctx.arc(rings[k], rings[k + 1], 14, 0, 2 * Math.PI); }
      ctx.stroke();
    }
    if (labels) {
      ctx.fillStyle = "#dde5ee"; ctx.font = "11px system-ui, sans-serif";
      for (const id in drawn) ctx.fillText(id, drawn[id].x + 9, drawn[id].y + 12);
    }
  }

  _pick(p) {
    const { ctx, view: v } = this;
    const points = this.model.pathPoints || [];
    if (points.length > 1) {
      // the path being drawn: its legs dashed, each waypoint numbered
      ctx.save(); ctx.strokeStyle = "#46c26b"; ctx.setLineDash([6, 4]); ctx.lineWidth = 1.5; ctx.beginPath();
      points.forEach((q, k) => { const s = v.toScreen(q.e, q.n); if (k) ctx.lineTo(s.x, s.y); else ctx.moveTo(s.x, s.y); });
      ctx.stroke(); ctx.restore();
      ctx.fillStyle = "#46c26b"; ctx.font = "11px system-ui, sans-serif";
      points.forEach((q, k) => { const s = v.toScreen(q.e, q.n); ctx.fillRect(s.x - 3, s.y - 3, 6, 6); ctx.fillText(String(k + 1), s.x + 6, s.y - 6); });
    }
    const s = v.toScreen(p.e, p.n);
    ctx.strokeStyle = "#46c26b"; ctx.setLineDash([4, 3]); ctx.lineWidth = 2; ctx.beginPath();
    ctx.arc(s.x, s.y, 11, 0, 2 * Math.PI); ctx.stroke(); ctx.setLineDash([]);
    ctx.beginPath(); ctx.moveTo(s.x - 16, s.y); ctx.lineTo(s.x + 16, s.y); ctx.moveTo(s.x, s.y - 16); ctx.lineTo(s.x, s.y + 16); ctx.stroke();
    ctx.fillStyle = "#46c26b"; ctx.font = "11px system-ui, sans-serif"; ctx.fillText(points.length > 1 ? "path end" : "new goal", s.x + 14, s.y - 12);
  }

  _scaleBar() {
    const { ctx, view: v } = this;
    const m = niceLength(v.scale), px = m * v.scale, x = 16, y = v.h - 18;
    ctx.strokeStyle = "#dde5ee"; ctx.lineWidth = 2; ctx.beginPath();
    ctx.moveTo(x, y - 5); ctx.lineTo(x, y); ctx.lineTo(x + px, y); ctx.lineTo(x + px, y - 5); ctx.stroke();
    ctx.fillStyle = "#dde5ee"; ctx.font = "12px system-ui, sans-serif"; ctx.fillText(formatMetres(m), x + 4, y - 7);
  }

  _north() {
    const { ctx, view: v } = this;
    const x = v.w - 28, y = 44;
    ctx.fillStyle = "#dde5ee"; ctx.beginPath();
    ctx.moveTo(x, y - 18); ctx.lineTo(x + 7, y); ctx.lineTo(x, y - 5); ctx.lineTo(x - 7, y); ctx.closePath(); ctx.fill();
    ctx.font = "bold 12px system-ui, sans-serif"; ctx.textAlign = "center"; ctx.fillText("N", x, y + 14); ctx.textAlign = "start";
  }
}
