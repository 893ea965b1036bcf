// The map's view of the mission frame (ENU metres from home, north up) and the
// geodesy the cursor readout needs. Pure functions and one small class: no DOM.

const EARTH_RADIUS_M = 6378137.0;

// Screen <-> ENU for a canvas of w x h CSS pixels: (ce, cn) is the frame point at the
// centre, scale the pixels per metre. North is up, so screen y grows southwards.
export class View {
  constructor() { this.ce = 0; this.cn = 0; this.scale = 2; this.w = 1; this.h = 1; }
  toScreen(e, n) { return { x: this.w / 2 + (e - this.ce) * this.scale, y: this.h / 2 - (n - this.cn) * this.scale }; }
  toEnu(x, y) { return { e: this.ce + (x - this.w / 2) / this.scale, n: this.cn - (y - this.h / 2) / this.scale }; }
  panBy(dx, dy) { this.ce -= dx / this.scale; this.cn += dy / this.scale; }
  // Zoom by `factor` keeping the frame point under (x, y) where it is.
  zoomAt(x, y, factor) {
    const p = this.toEnu(x, y);
    this.scale = Math.min(200, Math.max(0.01, this.scale * factor));
    const q = this.toEnu(x, y);
    this.ce += p.e - q.e; this.cn += p.n - q.n;
  }
  // Fit a box [e0, n0, e1, n1] with a margin; at least `minSpanM` across.
  fit(box, minSpanM = 60) {
    const [e0, n0, e1, n1] = box;
    this.ce = (e0 + e1) / 2; this.cn = (n0 + n1) / 2;
    const span = Math.max(e1 - e0, n1 - n0, minSpanM) * 1.25;
    this.scale = Math.min(this.w, this.h) / span;
  }
}

// Latitude/longitude of an ENU point from home: the local tangent plane, good to
// centimetres over a few kilometres (the scale of a swarm's mission frame).
export function enuToLatLon(home, e, n) {
  const lat = home.lat_deg + (n / EARTH_RADIUS_M) * (180 / Math.PI);
  const lon = home.lon_deg + (e / (EARTH_RADIUS_M * Math.cos(home.lat_deg * Math.PI / 180))) * (180 / Math.PI);
  return { lat, lon };
}

// The inverse: ENU metres from home of a latitude/longitude, on the same tangent plane.
export function latLonToEnu(home, lat, lon) {
  const n = (lat - home.lat_deg) * (Math.PI / 180) * EARTH_RADIUS_M;
  const e = (lon - home.lon_deg) * (Math.PI / 180) * EARTH_RADIUS_M * Math.cos(home.lat_deg * Math.PI / 180);
  return { e, n };
}

// Web Mercator ("slippy map") tiles: the zoom whose pixels are about `mPerPx` at `lat`,
// a tile's number from a position, and a tile corner's position.
export function tileZoom(lat, mPerPx) {
  const z = Math.log2(156543.03392 * Math.cos(lat * Math.PI / 180) / mPerPx);
  return Math.max(0, Math.min(19, Math.round(z)));
}
export function tileOf(lat, lon, z) {
  const k = 2 ** z, r = lat * Math.PI / 180;
  return { x: Math.floor((lon + 180) / 360 * k), y: Math.floor((1 - Math.log(Math.tan(r) + 1 / Math.cos(r)) / Math.PI) / 2 * k) };
}
export function tileCorner(x, y, z) {
  const k = 2 ** z;
  return { lat: Math.atan(Math.sinh(Math.PI * (1 - 2 * y / k))) * 180 / Math.PI, lon: x / k * 360 - 180 };
}

// A round length (1, 2 or 5 times a power of ten) drawn about `targetPx` long.
export function niceLength(scalePxPerM, targetPx = 110) {
  const raw = targetPx / scalePxPerM;
  const p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const k of [5, 2, 1]) if (k * p <= raw) return k * p;
  return p;
}

export function formatMetres(m) {
  return m >= 1000 ? `${(m / 1000).toFixed(m >= 10000 ? 0 : 1)} km` : `${m >= 1 ? m.toFixed(0) : m.toFixed(1)} m`;
}

// Vehicle ids an event's text names: "vehicle 3", "vehicles 2 and 5", "vehicles 1, 4 and 7".
export function namedVehicles(text) {
  const ids = new Set();
  const re = /\bvehicles?\s+(\d+(?:\s*(?:,|and|&)\s*\d+)*)/gi;
  let m;
  while ((m = re.exec(text)) !== null) for (const d of m[1].match(/\d+/g)) ids.add(Number(d));
  return ids;
}

// The state a vehicle is drawn in, from its row and its mission's state.
export const STATES = {
  ready: { colour: "#46c26b", label: "ready" },
  flying: { colour: "#4ea1ff", label: "flying" },
  held: { colour: "#c084fc", label: "held (hovering)" },
  landing: { colour: "#f5a524", label: "landing / RTL" },
  lost: { colour: "#e5484d", label: "lost" },
  idle: { colour: "#8897a8", label: "not ready" },
};

const FLYING_STATES = new Set(["preparing", "flying"]);

export function vehicleState(v, missionState) {
  if (v.lost) return "lost";
  if (v.armed) {
    if (v.mode === "LAND" || v.mode === "RTL" || missionState === "landing") return "landing";
    return v.mission && FLYING_STATES.has(missionState) ? "flying" : "held";
  }
  return v.ready ? "ready" : "idle";
}
