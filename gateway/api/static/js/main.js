// The dashboard: state fed by /mesh, /zones and the /ws stream; the plan redrawn on every
// animation frame. `window.pcc` exposes the state and the plan (the browser tests read them).
import { api, liveStream, onTokenNeeded, token } from "./api.js";
import { Calibration } from "./calibration.js";
import { bbox, linkState, shownLinkState } from "./geometry.js";
import { History } from "./history.js";
import { Plan } from "./plan.js";
import { Zones } from "./zones.js";
import { $ } from "./dom.js";

const STALE_AFTER_S = 1.0;
const TRAIL_MAX = 400;
const CHART_LOG_S = 30; // chart positions kept for the calibration preview

const state = {
  mesh: null, nodesById: {}, linkStates: {}, linkRaw: {}, nodeConnected: {},
  zones: [], occupied: new Set(), selectedZone: null, draft: null,
  trail: [], marker: null, lastPosition: null, lastLocal: 0, frames: 0,
  chartLog: [], connected: false, stale: false, staleForS: 0,
  calibration: { spots: [], current: -1, capturing: null, serverFit: null },
  history: { active: false, heat: true, grid: null, positions: [], shown: [], marker: null, events: [] },
};

const plan = new Plan($("plan"), state);
const zones = new Zones(state, plan);
const calibration = new Calibration(state);
const history = new History(state, plan);
window.pcc = { state, plan, zones, calibration, history };

onTokenNeeded(() => new Promise((resolve) => {
  const d = $("token-dialog");
  $("token-input").value = "";
  d.onclose = () => resolve(d.returnValue === "ok" ? $("token-input").value : null);
  d.showModal();
}));
$("token-btn").onclick = async () => {
  const d = $("token-dialog");
  $("token-input").value = token.get();
  d.onclose = () => { if (d.returnValue === "ok") token.set($("token-input").value); showToken(); };
  d.showModal();
};
function showToken() { $("token-btn").textContent = token.get() ? "token set" : "set token"; }

async function loadMesh() {
  const mesh = await api("GET", "/mesh");
  state.mesh = mesh;
  state.nodesById = Object.fromEntries(mesh.nodes.map((n) => [n.id, n]));
  const outline = [...(mesh.room || []), ...(mesh.walk_zone || []), ...mesh.nodes.map((n) => [n.x, n.y])];
  const b = bbox(outline);
  const m = mesh.room ? 0.3 : 1.0;
  plan.setBounds({ x0: b.x0 - m, x1: b.x1 + m, y0: b.y0 - m, y1: b.y1 + m });
}

function onPosition(p) {
  const now = performance.now();
  state.lastPosition = p;
  state.lastLocal = now;
  state.frames += 1;
  if (p.chart) state.chartLog.push({ t: p.t, u: p.chart[0], v: p.chart[1] }); // null while nobody is there
  while (state.chartLog.length && state.chartLog[0].t < p.t - CHART_LOG_S) state.chartLog.shift();
  if (Array.isArray(p.zones)) zones.onOccupied(p.zones);
  const present = p.present !== false && p.present !== null && p.x !== null && p.y !== null;
  state.marker = { x: present ? p.x : null, y: present ? p.y : null, t: p.t, seq: p.seq, quality: p.quality,
    present: p.present, calibrated: p.calibrated, people: p.people };
  if (present) {
    state.trail.push({ x: p.x, y: p.y, tLocal: now });
    if (state.trail.length > TRAIL_MAX) state.trail.shift();
  } else {
    state.trail = [];
  }
}

let shownSeq = null;

function readouts() {
  const p = state.lastPosition;
  if (!p || p.seq === shownSeq) return;
  shownSeq = p.seq;
  const score = p.presence_score !== undefined && p.presence_score !== null ? ` (score ${Number(p.presence_score).toFixed(2)})` : "";
  if (p.present !== false && p.people >= 2) {  // two or more: no one position is right (docs/people.md)
    $("l-xy").textContent = "- (two or more people)";
    $("l-presence").textContent = `two or more people${score}`;
    $("readout").textContent = `two or more people  #${p.seq}`;
  } else if (p.present === false) {
    $("l-xy").textContent = "-";
    $("l-presence").textContent = `nobody${score}`;
    $("readout").textContent = `nobody in the room  #${p.seq}`;
  } else if (p.present === null) {
    $("l-xy").textContent = "-";
    $("l-presence").textContent = "not known yet (learning the empty room)";
    $("readout").textContent = `learning the empty room  #${p.seq}`;
  } else if (p.x === null) {
    $("l-xy").textContent = p.chart ? `uncalibrated, chart (${p.chart[0].toFixed(3)}, ${p.chart[1].toFixed(3)})` : "-";
    $("l-presence").textContent = p.present === true ? `present${score}` : "-";
    $("readout").textContent = `uncalibrated  #${p.seq}`;
  } else {
    $("l-xy").textContent = `x ${p.x.toFixed(2)} m, y ${p.y.toFixed(2)} m`;
    $("l-presence").textContent = p.present === true ? `present${score}` : "present (no presence score)";
    $("readout").textContent = `x ${p.x.toFixed(2)} m  y ${p.y.toFixed(2)} m  #${p.seq}`;
  }
  $("l-quality").textContent = `${Number(p.quality ?? 0).toFixed(2)}, ${p.n_links} links${p.degraded ? ", degraded" : ""}`;
  $("l-latency").textContent = p.latency_ms === undefined ? "-" : `${Number(p.latency_ms).toFixed(1)} ms (this position)`;
}

function environmentWarning(h) {
  const env = h.environment_change;
  const el = $("env-warning");
  if (env === undefined || env === null) { el.hidden = true; return; }
  const score = typeof env === "number" ? env : env.score;
  const warn = typeof env === "object" ? (env.warning || env.recalibrate) : null;
  if (!warn) { el.hidden = true; return; }
  el.hidden = false;
  el.textContent = `The room has changed${score !== undefined ? ` (score ${Number(score).toFixed(2)})` : ""}: ` +
    `${typeof warn === "string" ? warn + " " : ""}recalibrate (Calibration, propose spots).`;
}

function onHealth(h) {
  $("rate").textContent = `${h.positions.rate_hz.toFixed(1)} Hz`;
  $("l-rate").textContent = `${h.positions.rate_hz.toFixed(1)} positions/s`;
  const inf = h.inference;
  $("latency").textContent = `latency p50 ${inf.latency_ms_p50 ?? "-"} ms`;
  const sf = h.superframe;
  $("h-sf").textContent = sf ? `${sf.rate_hz.toFixed(1)} Hz, ${sf.degraded} degraded of ${sf.epochs}` : "no acquisition";
  $("h-model").textContent = h.model ? `${h.model.arch ?? "?"} ${String(h.model.sha256).slice(0, 10)}` : "-";
  for (const l of h.links || []) {
    const raw = linkState(l.age_frames);
    state.linkStates[l.link] = shownLinkState(state.linkRaw[l.link], raw);
    state.linkRaw[l.link] = raw;
  }
  const rows = (h.nodes || []).map((n) => {
    state.nodeConnected[n.id] = n.connected;
    return `<tr class="${n.connected ? "" : "lost"}"><td>${n.id}</td><td>${n.role}</td><td>${n.state}</td>` +
      `<td>${n.reports_per_s.toFixed(0)}</td><td>${n.crc_errors}</td></tr>`;
  });
  $("h-nodes").tBodies[0].innerHTML = rows.join("");
  calibration.onHealth(h);
  environmentWarning(h);
}

function setConnected(on, retryS) {
  state.connected = on;
  $("conn").textContent = on ? "live" : `disconnected, retrying in ${retryS} s`;
  $("conn").className = `badge ${on ? "on" : "off"}`;
}

async function refresh() { // after every (re)connection: the gateway may have restarted
  await loadMesh();
  await zones.load();
  await calibration.loadHistory();
}

function frame(now) {
  const age = state.lastLocal ? (now - state.lastLocal) / 1000 : 0;
  state.stale = state.connected && state.lastLocal > 0 && age > STALE_AFTER_S;
  state.staleForS = age;
  $("stale").hidden = !state.stale;
  if (state.stale) $("stale").textContent = `stale ${age.toFixed(1)} s`;
  readouts();
  plan.draw(now);
  requestAnimationFrame(frame);
}

showToken();
liveStream({
  open: () => { setConnected(true); refresh().catch((e) => console.warn("refresh failed", e)); },
  close: (retryS) => setConnected(false, retryS),
  message: (m) => {
    if (m.type === "position") onPosition(m);
    else if (m.type === "health") onHealth(m);
    else if (m.type === "zone") zones.onZoneEvent(m);
  },
});
requestAnimationFrame(frame);
