// The token and the live stream. The token lives in sessionStorage (this tab only),
// goes out as "Authorization: Bearer" on every request, and never into a URL or a log.
// EventSource cannot send headers, so the server-sent events are read with fetch() and
// a ReadableStream, reconnecting with backoff when the stream drops.

const TOKEN_KEY = "swarm-gcs.token";
const STALL_MS = 6000;            // the server sends something at least every 2 s
const BACKOFF_S = [1, 2, 4, 8, 15];

export function getToken() { return sessionStorage.getItem(TOKEN_KEY) || ""; }
export function setToken(t) { if (t) sessionStorage.setItem(TOKEN_KEY, t); else sessionStorage.removeItem(TOKEN_KEY); }

export function authHeaders(extra = {}) {
  const t = getToken();
  return t ? { ...extra, Authorization: `Bearer ${t}` } : { ...extra };
}

export class AuthError extends Error {}

// fetch() a JSON route with the token; AuthError on 401, Error naming the detail otherwise.
export async function api(path, { method = "GET", body } = {}) {
  const init = { method, headers: authHeaders(body === undefined ? {} : { "Content-Type": "application/json" }) };
  if (body !== undefined) init.body = JSON.stringify(body);
  const r = await fetch(path, init);
  if (r.status === 401) throw new AuthError("the service refused the token (401)");
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = text; }
  if (!r.ok) {
    const err = new Error(describeError(r.status, data));
    err.status = r.status;
    throw err;
  }
  return data;
}

function describeError(status, data) {
  const d = data && data.detail;
  if (Array.isArray(d)) return `${status}: ` + d.map(e => `${(e.loc || []).join(".")}: ${e.msg}`).join("\n");
  return `${status}: ${typeof d === "string" ? d : JSON.stringify(data)}`;
}

// Reads /console/live for as long as it is started. Callbacks:
//   onFrame(frame)            every frame
//   onState(kind, text)       kind: "live" | "connecting" | "auth" | "dropped" | "down" | "error"
export class LiveStream {
  constructor({ rateHz = 10, onFrame, onState }) {
    this.rateHz = rateHz; this.onFrame = onFrame; this.onState = onState;
    this.seq = null; this.attempt = 0; this.running = false; this.controller = null;
    this.timer = null; this.frames = 0;
  }

  start() {
    if (this.running) return;
    this.running = true; this.attempt = 0; this._connect();
  }

  stop() {
    this.running = false;
    clearTimeout(this.timer);
    if (this.controller) this.controller.abort();
  }

  async _connect() {
    if (!this.running) return;
    this.onState("connecting", "connecting…");
    const controller = new AbortController();
    this.controller = controller;
    let url = `/console/live?rate_hz=${this.rateHz}`;
    if (this.seq !== null) url += `&after=${this.seq}`;
    let response;
    try {
      response = await fetch(url, { headers: authHeaders(), signal: controller.signal, cache: "no-store" });
    } catch (e) {
      if (!this.running) return;
      return this._retry("down", "Cannot reach the ground station: the service has stopped or the network is down.");
    }
    if (response.status === 401) {
      this.running = false;
      this.onState("auth", "The service refused the token (401): enter it again.");
      return;
    }
    if (!response.ok) {
      return this._retry("error", `The live stream was refused (${response.status}).`);
    }
    this.attempt = 0;
    this.onState("live", "live");
    let why = "The live stream ended (the service may be stopping).";
    try {
      await this._read(response.body, controller);
    } catch (e) {
      if (!this.running) return;
      why = e && e.stalled ? "The live stream stalled: no data for 6 s." : "The live stream dropped.";
    }
    if (this.running) this._retry("dropped", why);
  }

  async _read(body, controller) {
    const reader = body.getReader();
    const decoder = new TextDecoder();
    let buffer = "";
    let stalled = false;
    let watchdog = setTimeout(() => { stalled = true; controller.abort(); }, STALL_MS);
    try {
      for (;;) {
        let chunk;
        try { chunk = await reader.read(); } catch (e) { if (stalled) e.stalled = true; throw e; }
        if (chunk.done) return;
        clearTimeout(watchdog);
        watchdog = setTimeout(() => { stalled = true; controller.abort(); }, STALL_MS);
        buffer += decoder.decode(chunk.value, { stream: true });
        let cut;
        while ((cut = buffer.indexOf("\n\n")) >= 0) {
          const block = buffer.slice(0, cut);
          buffer = buffer.slice(cut + 2);
          const data = block.split("\n").filter(l => l.startsWith("data:")).map(l => l.slice(5).trimStart()).join("\n");
          if (!data) continue;
          const frame = JSON.parse(data);
          this.seq = frame.seq;
          this.frames += 1;
          this.onFrame(frame);
        }
      }
    } finally {
      clearTimeout(watchdog);
    }
  }

  _retry(kind, text) {
    const delay = BACKOFF_S[Math.min(this.attempt, BACKOFF_S.length - 1)];
    this.attempt += 1;
    const due = Date.now() + delay * 1000;
    const tick = () => {
      if (!this.running) return;
      const left = Math.ceil((due - Date.now()) / 1000);
      if (left <= 0) { this._connect(); return; }
      this.onState(kind, `${text} Reconnecting in ${left} s…`);
      this.timer = setTimeout(tick, Math.min(1000, due - Date.now()));
    };
    tick();
  }
}
