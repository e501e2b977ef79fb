// The dashboard: follows the twins over /ws/telemetry, steers them over the REST API, and
// plays recordings back. Every API error is shown to the user; the socket reconnects by itself
// after a restart, and the embedded 3-D scene is reloaded when the service comes back.
//
// The views (charts, tables) read a Store (timeline.js) at the instant the Cursor shows: live,
// the store fills from the socket and keeps a scroll-back of the last minutes; a recording
// fills its own store from GET /api/recordings/{id}/frames, a span at a time around the cursor.
// They are drawn at most once per animation frame, and only when what they show has changed.
//
// The navigation's alarms cannot be missed: a guide line lost (with what the vehicle does
// about it) or a stalled vehicle, of either twin at the instant shown, and a fault of the
// simulation loop, fill a red banner that stays on top of the page; the header shows each
// twin's line state as a badge, and every change of it is a mark on the time axis and a row of
// the event list.
"use strict";

const DEG = 180 / Math.PI;
// The paper's Table 3, mean deviation in cm (Zhang et al. 2019).
const PAPER_TABLE3 = {
  trapezoid: { improved: [1.5, 1.7], conventional: [3.2, 3.8] },
  curve: { improved: [2.2, 2.4], conventional: [3.7, 4.2] },
};
const SWITCHES = ["heading_filter", "fuzzy_pid", "nail_correction"];
const MAX_NAIL_ROWS = 12;
const MAX_EVENT_ROWS = 12;
// What the vehicle does about a lost or uncertain line (navigation.line.response), as a driver
// reads it.
const RESPONSE_TEXT = {
  stop: "stopped, alarm raised", sweep: "sweeping for the line", none: "driving on without it",
  standstill: "stopped to read the gyro's drift at rest",
};
const TABLE_PERIOD_MS = 100; // tables and the seek bar: at most ten times a second
const PAGE_FRAMES = 5000; // the frames endpoint's largest page
const RESTART_SLACK_S = 3; // a boot time that moved more than this is another process
const STORAGE_KEY = "agv-twin-dashboard";
const CURSOR_PERIOD_MS = 200; // the scene's replay cursor: at most five writes a second
// Where a scenario came from (ScenarioInfo.origin), in words.
const ORIGIN_TEXT = {
  defaults: "the built-in defaults", file: "from the --config file", api: "loaded with PUT /api/scenario",
};

const $ = (id) => document.getElementById(id);
const state = {
  mode: null, preset: null, socket: null, token: null, backoffMs: 500, lastSeq: -1, pathRev: null,
  run: null, boot: null, connected: false, everConnected: false, loopState: null,
  compare: undefined, // null: none runs; undefined: not known (no /api/compare)
  drift: null, recordings: [], recording: null, playback: null, status: null, fault: null,
  alarms: [], // the navigation's alarms at the instant shown: [{twin, what}]
  modeChanges: 0, // switch changes sent and not yet answered: the switches show the user's choice
  features: { compare: false, recordings: false, cursor: false, scenarioView: false },
  scenarioKey: null, // what the scenario box shows (name, origin, fit)
};

// ------------------------------------------------------------------------------- errors

let errorTimer = null;
function showError(message) {
  setText($("error-text"), message);
  $("errors").hidden = false;
  clearTimeout(errorTimer);
  errorTimer = setTimeout(() => { $("errors").hidden = true; }, 12000);
}
$("error-close").addEventListener("click", () => { $("errors").hidden = true; });

class ApiError extends Error {
  constructor(message, status) { super(message); this.status = status; }
}

// ------------------------------------------------------------------------------- token
// Steering may need a token (AGV_TWIN_TOKEN). It is asked for on the first 401 and kept for
// this tab's session only (sessionStorage), then sent as a bearer header.

const TOKEN_KEY = "agv-twin-token";
let tokenWaiters = [];

function storedToken() {
  try { return sessionStorage.getItem(TOKEN_KEY); } catch { return null; }
}

function askToken() {
  $("token-box").hidden = false;
  $("token-input").focus();
  return new Promise((resolve) => { tokenWaiters.push(resolve); });
}

$("token-form").addEventListener("submit", (event) => {
  event.preventDefault();
  const token = $("token-input").value.trim();
  if (!token) return;
  try { sessionStorage.setItem(TOKEN_KEY, token); } catch { /* storage off: keep it in memory */ }
  state.token = token;
  $("token-input").value = "";
  $("token-box").hidden = true;
  const waiters = tokenWaiters;
  tokenWaiters = [];
  waiters.forEach((resolve) => resolve(token));
});

async function api(method, url, body, retried = false) {
  const options = { method, headers: {} };
  if (body !== undefined) {
    options.headers["Content-Type"] = "application/json";
    options.body = JSON.stringify(body);
  }
  const token = state.token || storedToken();
  if (token) options.headers.Authorization = `Bearer ${token}`;
  let response;
  try {
    response = await fetch(url, options);
  } catch (err) {
    throw new ApiError(`${method} ${url}: the service does not answer (${err.message})`, 0);
  }
  let data = null;
  try { data = await response.json(); } catch { /* an empty or non-JSON body */ }
  if (response.status === 401 && !retried) {
    // A missing or wrong token: forget it, ask for one, and try once more with it.
    try { sessionStorage.removeItem(TOKEN_KEY); } catch { /* nothing kept */ }
    state.token = null;
    showError(`${method} ${url} → 401: enter the token to steer`);
    await askToken();
    return api(method, url, body, true);
  }
  if (!response.ok) {
    const detail = data && data.detail ? data.detail : response.statusText;
    throw new ApiError(`${method} ${url} → ${response.status}: ${detail}`, response.status);
  }
  return data;
}

// Runs an action from a control; any failure lands in the error banner.
function act(fn) {
  return async (event) => {
    if (event) event.preventDefault();
    try { await fn(); } catch (err) { showError(err.message); }
  };
}

// ----------------------------------------------------------------------- preferences
// The view's own choices (scales, span, CSV fields), kept in this browser.

const prefs = (() => {
  try { return JSON.parse(localStorage.getItem(STORAGE_KEY)) || {}; } catch { return {}; }
})();
function savePrefs() {
  try { localStorage.setItem(STORAGE_KEY, JSON.stringify(prefs)); } catch { /* storage off */ }
}

// ------------------------------------------------------------------------------- rows
// One telemetry frame as a row of numbers (and the mode's name): what the charts, tables and
// the CSV read. null (a NaN on the wire) becomes NaN.

const num = (v) => (v === null || v === undefined ? NaN : v);
const wrap = (a) => a - 2 * Math.PI * Math.round(a / (2 * Math.PI));

// The fields of a row: key (a CSV column), what it is, its group.
const FIELDS = [
  ["true_x_m", "true x, m", "poses"], ["true_y_m", "true y, m", "poses"],
  ["true_yaw_deg", "true yaw, °", "poses"],
  ["estimate_x_m", "estimated x, m", "poses"], ["estimate_y_m", "estimated y, m", "poses"],
  ["estimate_yaw_deg", "estimated yaw, °", "poses"],
  ["dead_reckoning_x_m", "dead reckoning x, m", "poses"],
  ["dead_reckoning_y_m", "dead reckoning y, m", "poses"],
  ["heading_error_deg", "filtered heading − truth, °", "heading"],
  ["heading_sigma_deg", "filter σ (√P), °", "heading"],
  ["in_use_error_deg", "heading steered by − truth, °", "heading"],
  ["inertial_error_deg", "inertial heading − truth, °", "heading"],
  ["innovation_deg", "innovation, °", "heading"],
  ["innovation_sigma_deg", "innovation σ (√S), °", "heading"],
  ["drift_estimate_deg", "drift state, °", "heading"],
  ["gyro_bias_dps", "gyro bias (truth), °/s", "heading"],
  ["cross_track_mm", "cross-track error, mm", "guidance"],
  ["v_cmd_m_s", "commanded speed, m/s", "guidance"],
  ["omega_cmd_rad_s", "commanded yaw rate, rad/s", "guidance"],
  ["progress_m", "progress along the path, m", "guidance"],
  ["left_setpoint_rad_s", "left setpoint, rad/s", "wheels"],
  ["left_measured_rad_s", "left measured, rad/s", "wheels"],
  ["right_setpoint_rad_s", "right setpoint, rad/s", "wheels"],
  ["right_measured_rad_s", "right measured, rad/s", "wheels"],
  ["left_kp", "left Kp", "wheels"], ["left_ki", "left Ki", "wheels"], ["left_kd", "left Kd", "wheels"],
  ["right_kp", "right Kp", "wheels"], ["right_ki", "right Ki", "wheels"], ["right_kd", "right Kd", "wheels"],
  ["mean_abs_x_dev_m", "mean |x| deviation, m", "metrics"],
  ["mean_abs_y_dev_m", "mean |y| deviation, m", "metrics"],
  ["heading_rms_deg", "heading RMS error, °", "metrics"],
  ["max_cross_track_m", "max cross-track, m", "metrics"],
  ["laps", "laps", "metrics"], ["distance_m", "distance, m", "metrics"],
  ["line_state", "guide line state", "navigation"],
  ["missed_in_row", "nails missed in a row", "navigation"],
  ["cross_sigma_mm", "σ across the path at the bar, mm", "navigation"],
  ["line_response", "response to a lost line", "navigation"],
  ["stalled", "stalled (1) or not (0)", "navigation"],
  ["mode", "mode", "state"], ["t_s", "simulated time of the run, s", "state"], ["run", "run", "state"],
];
const CSV_DEFAULT = ["true_x_m", "true_y_m", "estimate_x_m", "estimate_y_m", "heading_error_deg",
  "heading_sigma_deg", "inertial_error_deg", "cross_track_mm", "mode"];

function rowOf(frame) {
  const h = frame.headings;
  const f = frame.filter;
  const g = frame.guidance;
  const w = frame.wheels;
  const m = frame.metrics;
  const nav = frame.navigation;
  return {
    t_s: frame.t_s,
    run: frame.run,
    mode: frame.mode.name,
    heading_filter: frame.mode.heading_filter,
    // With the filter off, the vehicle steers by the inertial unit's angle as handed over.
    filter_off: !frame.mode.heading_filter,
    true_x_m: frame.true_pose.x_m,
    true_y_m: frame.true_pose.y_m,
    true_yaw_deg: frame.true_pose.yaw_rad * DEG,
    estimate_x_m: frame.estimate.x_m,
    estimate_y_m: frame.estimate.y_m,
    estimate_yaw_deg: frame.estimate.yaw_rad * DEG,
    dead_reckoning_x_m: frame.dead_reckoning.x_m,
    dead_reckoning_y_m: frame.dead_reckoning.y_m,
    heading_error_deg: wrap(h.filtered_rad - h.true_rad) * DEG,
    inertial_error_deg: wrap(h.inertial_rad - h.true_rad) * DEG,
    in_use_error_deg: wrap(frame.estimate.yaw_rad - h.true_rad) * DEG,
    heading_sigma_deg: Math.sqrt(num(f.p_heading_rad2)) * DEG,
    innovation_deg: num(f.innovation_rad) * DEG,
    innovation_sigma_deg: Math.sqrt(num(f.innovation_variance_rad2)) * DEG,
    drift_estimate_deg: num(f.drift_rad) * DEG,
    gyro_bias_dps: frame.faults.gyro_bias_rad_s * DEG,
    cross_track_mm: frame.guidance.cross_track_m * 1000,
    v_cmd_m_s: g.v_cmd_m_s,
    omega_cmd_rad_s: g.omega_cmd_rad_s,
    progress_m: g.progress_m,
    left_setpoint_rad_s: w.left.setpoint_rad_s,
    left_measured_rad_s: w.left.measured_rad_s,
    right_setpoint_rad_s: w.right.setpoint_rad_s,
    right_measured_rad_s: w.right.measured_rad_s,
    left_kp: w.left.kp, left_ki: w.left.ki, left_kd: w.left.kd,
    right_kp: w.right.kp, right_ki: w.right.ki, right_kd: w.right.kd,
    mean_abs_x_dev_m: num(m.mean_abs_x_dev_m),
    mean_abs_y_dev_m: num(m.mean_abs_y_dev_m),
    heading_rms_deg: num(m.heading_rms_error_rad) * DEG,
    inertial_rms_deg: num(m.inertial_heading_rms_error_rad) * DEG,
    max_cross_track_m: num(m.max_cross_track_m),
    laps: m.laps,
    distance_m: num(m.distance_m),
    line_state: nav.line.state,
    missed_in_row: nav.line.missed_in_row,
    cross_sigma_mm: num(nav.line.cross_sigma_m) * 1000,
    line_since_t_s: nav.line.since_t_s,
    line_response: nav.line.response,
    stalled: nav.stalled,
  };
}

function nailOf(frame) {
  return {
    t: frame.t_s,
    twin: frame.twin,
    kind: frame.kind,
    nail_id: frame.nail_id,
    delta_d_mm: frame.delta_d_m === null ? NaN : frame.delta_d_m * 1000,
    correction_mm: num(frame.correction_m) * 1000,
    heading_fix_deg: num(frame.heading_correction_rad) * DEG,
  };
}

// How loud a line state is: lost an alarm, degraded a warning, locked good news.
const LINE_LEVEL = { lost: "alarm", degraded: "warn", locked: "ok" };

// An event that deserves a mark on the time axis and a row of the event list (mode changes
// come from the rows): {t, twin, kind, text (short, on the charts), detail, level}.
function markOf(frame) {
  const d = frame.data;
  let text = null, detail = "", level = null;
  if (frame.kind === "fault") text = d.active ? `drift ${d.bias_dps} °/s` : "drift cleared";
  else if (frame.kind === "loop" && d.state === "fault") {
    text = "fault"; detail = d.reason || ""; level = "alarm";
  } else if (frame.kind === "loop" && d.state === "recovered") { text = "recovered"; level = "ok"; }
  else if (frame.kind === "compare") text = d.action === "removed" ? "compare off" : "compare on";
  else if (frame.kind === "sim" && (d.action === "paused" || d.action === "resumed")) text = d.action;
  else if (frame.kind === "line") {
    text = `line ${d.state}`;
    detail = [d.reason, d.previous ? `was ${d.previous}` : ""].filter(Boolean).join(", ");
    level = LINE_LEVEL[d.state] || null;
  } else if (frame.kind === "stall") {
    text = d.stalled ? "stalled" : "moving again";
    detail = `at ${fmt(d.progress_m, 2)} m along the path`;
    level = d.stalled ? "alarm" : "ok";
  } else if (frame.kind === "finished") text = "finished";
  return text === null ? null : { t: frame.t_s, twin: frame.twin, kind: frame.kind, text, detail, level };
}

// ------------------------------------------------------------------------------ views

const live = new Store();
const cursor = new Cursor();
// The store the views read: the live one, or a recording's while one is played.
const viewStore = () => (state.playback ? state.playback.store : live);

const COLOURS = {
  filtered: "#2b6cb0", inertial: "#dd6b20", inUse: "#319795", xtrack: "#c53030", innovation: "#2c7a7b",
  left: "#1f8a4c", leftSet: "#9ae6b4", right: "#2b6cb0", rightSet: "#90cdf4",
  compare: "#805ad5", compare2: "#d53f8c",
};
const DASH = [6, 3];

const scaleOf = (id) => () => {
  const value = $(id).value;
  return value === "auto" ? null : Number(value);
};

// name → [chart, legend entries [{label, color, dash, twin}]]
const CHARTS = {
  heading: {
    series: [
      { twin: "main", key: "heading_error_deg", color: COLOURS.filtered, label: "main: filtered" },
      { twin: "main", key: "inertial_error_deg", color: COLOURS.inertial, label: "main: inertial unit", fit: false },
      { twin: "main", key: "in_use_error_deg", color: COLOURS.inUse, label: "main: steered by (filter off)", fit: false, when: "filter_off" },
      { twin: "compare", key: "heading_error_deg", color: COLOURS.compare, dash: DASH, label: "compare: filtered" },
      { twin: "compare", key: "inertial_error_deg", color: COLOURS.compare2, dash: DASH, label: "compare: inertial unit", fit: false },
    ],
    bands: [
      { twin: "main", centre: "heading_error_deg", sigma: "heading_sigma_deg", color: COLOURS.filtered, k: [1, 2], label: "main: ±1σ, ±2σ" },
      { twin: "compare", centre: "heading_error_deg", sigma: "heading_sigma_deg", color: COLOURS.compare, k: [1], label: "compare: ±1σ", when: "heading_filter" },
    ],
    scale: scaleOf("scale-heading"),
    labels: true,
  },
  xtrack: {
    series: [
      { twin: "main", key: "cross_track_mm", color: COLOURS.xtrack, label: "main" },
      { twin: "compare", key: "cross_track_mm", color: COLOURS.compare, dash: DASH, label: "compare" },
    ],
    scale: scaleOf("scale-xtrack"),
  },
  wheels: {
    series: [
      { twin: "main", key: "left_setpoint_rad_s", color: COLOURS.leftSet, label: "left setpoint" },
      { twin: "main", key: "left_measured_rad_s", color: COLOURS.left, label: "left" },
      { twin: "main", key: "right_setpoint_rad_s", color: COLOURS.rightSet, label: "right setpoint" },
      { twin: "main", key: "right_measured_rad_s", color: COLOURS.right, label: "right" },
      { twin: "compare", key: "left_measured_rad_s", color: COLOURS.compare, dash: DASH, label: "compare: left" },
      { twin: "compare", key: "right_measured_rad_s", color: COLOURS.compare2, dash: DASH, label: "compare: right" },
    ],
  },
  innovation: {
    series: [
      { twin: "main", key: "innovation_deg", color: COLOURS.innovation, label: "main" },
      { twin: "compare", key: "innovation_deg", color: COLOURS.compare, dash: DASH, label: "compare" },
    ],
    bands: [
      { twin: "main", centre: null, sigma: "innovation_sigma_deg", color: COLOURS.innovation, k: [1], label: "main: ±√S" },
    ],
  },
  gains: {
    series: [
      { twin: "main", key: "left_kp", color: COLOURS.left, label: "left Kp" },
      { twin: "main", key: "right_kp", color: COLOURS.right, dash: [2, 2], label: "right Kp" },
      { twin: "compare", key: "left_kp", color: COLOURS.compare, dash: DASH, label: "compare: left Kp" },
      { twin: "compare", key: "right_kp", color: COLOURS.compare2, dash: DASH, label: "compare: right Kp" },
    ],
  },
};

const charts = {};
for (const [name, spec] of Object.entries(CHARTS)) {
  charts[name] = new TimeChart($(`chart-${name}`), {
    series: spec.series, bands: spec.bands || [], scale: spec.scale || (() => null), labels: spec.labels,
  });
}

// The legends: one entry per series and band, the compare twin's shown while it has rows (a
// band that shows only with a switch on, while that twin's latest row has it on).
function renderLegends(store) {
  const twins = store.twins();
  const latest = (twin) => store.tracks[twin].rows[store.tracks[twin].length - 1];
  const on = (entry) => twins.includes(entry.twin) && (!entry.when || Boolean(latest(entry.twin)[entry.when]));
  const key = Object.values(CHARTS).flatMap((spec) => (spec.bands || []).concat(spec.series).map(on)).join("");
  if (renderLegends.shown === key) return;
  renderLegends.shown = key;
  for (const [name, spec] of Object.entries(CHARTS)) {
    const box = $(`legend-${name}`);
    setText(box, "");
    const entries = [...(spec.bands || []).map((b) => ({ ...b, band: true })), ...spec.series];
    for (const entry of entries) {
      if (!on(entry)) continue;
      const item = document.createElement("span");
      item.className = "entry";
      item.dataset.twin = entry.twin;
      const swatch = document.createElement("i");
      swatch.className = entry.band ? "swatch band" : entry.dash ? "swatch dashed" : "swatch";
      swatch.style.setProperty("--c", entry.color);
      item.append(swatch, document.createTextNode(entry.label));
      box.appendChild(item);
    }
  }
}

// ------------------------------------------------------------------------------ drawing

let lastTables = 0;
let tableKey = null;

function frameLoop(now) {
  try { drawViews(now); } catch (err) { console.error(err); }
  requestAnimationFrame(frameLoop);
}

// Where the cursor is, within what can be shown: the live store's samples, or the whole of the
// recording being played (loaded or not yet).
function cursorNow(store) {
  const pb = state.playback;
  return pb ? cursor.now(pb.start, pb.end) : cursor.now(store.t0, store.t1);
}

function drawViews(now) {
  const store = viewStore();
  const { t, end } = cursorNow(store);
  if (end && !cursor.following && cursor.playing) {
    if (state.playback) cursor.pause(); // a recording stops at its end
    else cursor.follow(); // live playback caught up: follow again
    renderTimelineState();
  }
  const view = shownSpan(store, t);
  renderLegends(store);
  for (const chart of Object.values(charts)) chart.draw(view);
  if (now - lastTables >= TABLE_PERIOD_MS) {
    flushStatus();
    const key = `${store.version}|${t}`;
    if (key !== tableKey) {
      tableKey = key;
      renderTables(store, t);
      renderSeek(store, t);
    }
    lastTables = now;
  }
  if (state.playback) {
    loadAround(t);
    syncSceneCursor(state.playback, t, now);
  }
}
requestAnimationFrame(frameLoop);

// ------------------------------------------------------------------------ scene cursor
// While a recording plays, the 3-D scene shows it at the cursor (PUT /api/views/cursor, at most
// every CURSOR_PERIOD_MS and only when the instant moved); back to live, it is released
// (DELETE), and so it is when the page goes away.

const sceneCursor = {
  sent: null, at: -Infinity, busy: false, held: false, refused: null, pending: Promise.resolve(),
};

function syncSceneCursor(pb, t, now) {
  if (!state.features.cursor || !Number.isFinite(t) || sceneCursor.busy) return;
  if (now - sceneCursor.at < CURSOR_PERIOD_MS || sceneCursor.refused === pb.id) return;
  const key = `${pb.id}|${t}`;
  if (sceneCursor.sent === key) return;
  sceneCursor.busy = true;
  sceneCursor.held = true;
  sceneCursor.at = now;
  sceneCursor.sent = key;
  sceneCursor.pending = api("PUT", "/api/views/cursor", { recording: pb.id, t_s: t })
    .catch((err) => {
      if (err.status === 429) { sceneCursor.sent = null; return; } // the next one goes through
      if (err.status === 404 || err.status === 409) sceneCursor.refused = pb.id;
      showError(`the 3D scene cannot replay this recording: ${err.message}`);
    })
    .finally(() => { sceneCursor.busy = false; });
}

function releaseSceneCursor() {
  sceneCursor.sent = null;
  sceneCursor.refused = null;
  if (!state.features.cursor || !sceneCursor.held) return;
  sceneCursor.held = false;
  // After the cursor in flight, if any: a late PUT must not put the scene back in replay.
  sceneCursor.pending = sceneCursor.pending
    .then(() => api("DELETE", "/api/views/cursor"))
    .catch((err) => showError(err.message));
}

window.addEventListener("pagehide", () => {
  if (!sceneCursor.held) return;
  const headers = {};
  const token = state.token || storedToken();
  if (token) headers.Authorization = `Bearer ${token}`;
  fetch("/api/views/cursor", { method: "DELETE", headers, keepalive: true }).catch(() => {});
});

// The span the views show at cursor t: the last `span` seconds up to t, or, while there is
// less than that since the first sample (the recording's start), the first `span` seconds.
function shownSpan(store, t) {
  const span = Number($("tl-span").value);
  const first = state.playback ? state.playback.start : store.t0;
  const t0 = Number.isFinite(first) ? Math.max(t - span, first) : t - span;
  return { store, t0, t1: t0 + span, now: t, version: store.version };
}

function renderSeek(store, t) {
  const seek = $("tl-seek");
  const lo = state.playback ? state.playback.start : store.t0;
  const hi = state.playback ? state.playback.end : store.t1;
  if (!Number.isFinite(lo) || !Number.isFinite(hi)) {
    setText($("tl-time"), "–");
    return;
  }
  seek.min = String(lo);
  seek.max = String(Math.max(hi, lo + 0.01));
  if (document.activeElement !== seek) seek.value = String(t);
  const where = state.playback
    ? `recording ${state.playback.id}: ${fmt(t - lo, 2)} of ${fmt(hi - lo, 2)} s`
    : cursor.following ? "live" : `${fmt(hi - t, 1)} s behind live`;
  setText($("tl-time"), `t = ${fmt(t, 2)} s · ${where}`);
}

// ----------------------------------------------------------------------------- rendering

// Writes a text only when it changed: an unchanged write would still cost a layout.
function setText(element, value) {
  const text = String(value);
  if (element.textContent !== text) element.textContent = text;
}

function setHidden(element, hidden) {
  if (element.hidden !== hidden) element.hidden = hidden;
}

function setClass(element, value) {
  if (element.className !== value) element.className = value;
}

function fmt(value, digits) {
  return Number.isFinite(value) ? value.toFixed(digits) : "–";
}

const cm = (m) => `${fmt(m * 100, 2)} cm`;
const pct = (v) => (Number.isFinite(v) ? `${(v * 100).toFixed(0)} %` : "–");

function renderMode(mode) {
  state.mode = mode;
  const toggle = $("mode-toggle");
  setText(toggle, `mode: ${mode.name} (switch to ${mode.name === "improved" ? "conventional" : "improved"})`);
  toggle.dataset.mode = mode.name;
  // A frame or a page load that reports the mode before a change's answer must not flip a
  // switch back under the user's finger; the answer (or its failure) sets the switches.
  if (state.modeChanges > 0) return;
  SWITCHES.forEach((key) => { $(`sw-${key}`).checked = Boolean(mode[key]); });
}

// 1 − improved / conventional per axis; the twin in the improved mode is "improved" (else main).
function reductionOf(main, compare) {
  let improved = main, conventional = compare;
  if (compare.mode === "improved" && main.mode !== "improved") { improved = compare; conventional = main; }
  const one = (key) => (conventional[key] > 0 ? 1 - improved[key] / conventional[key] : NaN);
  return { x: one("mean_abs_x_dev_m"), y: one("mean_abs_y_dev_m") };
}

function renderTables(store, t) {
  const main = store.tracks.main ? store.tracks.main.rowAt(t) : null;
  const compare = store.tracks.compare ? store.tracks.compare.rowAt(t) : null;
  const cells = (prefix, row) => {
    setText($(`${prefix}-x`), row ? cm(row.mean_abs_x_dev_m) : "–");
    setText($(`${prefix}-y`), row ? cm(row.mean_abs_y_dev_m) : "–");
    setText($(`${prefix}-hrms`), row ? `${fmt(row.heading_rms_deg, 2)}°` : "–");
    setText($(`${prefix}-ct`), row ? cm(row.max_cross_track_m) : "–");
  };
  cells("m", main);
  cells("c", compare);
  setText($("m-label"), main ? `main, ${main.mode}` : "main");
  setText($("c-label"), compare ? `compare, ${compare.mode}` : "compare: off");
  $("row-compare").classList.toggle("off", !compare);
  const reduction = main && compare ? reductionOf(main, compare) : null;
  setText($("r-x"), reduction ? pct(reduction.x) : "–");
  setText($("r-y"), reduction ? pct(reduction.y) : "–");
  setText($("m-irms"), main ? fmt(main.inertial_rms_deg, 2) : "–");
  setText($("m-laps"), main ? String(main.laps) : "–");
  setText($("m-dist"), main ? fmt(main.distance_m, 1) : "–");
  renderPaper();
  renderReadout(main, compare);
  renderNails(store, t);
  renderNavigation(main, compare);
  renderEvents(store, t);
}

// The line badges, one per twin, and the navigation's alarms for the banner.
function renderNavigation(main, compare) {
  for (const [twin, row] of [["main", main], ["compare", compare]]) {
    const badge = $(`line-${twin}`);
    setHidden(badge, !row);
    if (!row) continue;
    const label = twin === "main" ? "line" : "compare: line";
    setText(badge, `${label} ${row.line_state}${row.stalled ? " · stalled" : ""}`);
    setClass(badge, `badge line-${row.line_state}${row.stalled ? " line-stalled" : ""}`);
    badge.title = `${twin} twin's guide line: ${lineText(row)}`;
  }
  const alarms = [];
  for (const [twin, row] of [["main", main], ["compare", compare]]) {
    if (!row) continue;
    const who = `${twin} twin`;
    if (row.line_state === "lost") {
      const response = RESPONSE_TEXT[row.line_response] || row.line_response;
      const why = [
        row.missed_in_row ? `${row.missed_in_row} nail${row.missed_in_row === 1 ? "" : "s"} missed in a row` : "",
        `σ across the path ${fmt(row.cross_sigma_mm, 0)} mm`,
        `since t = ${fmt(row.line_since_t_s, 1)} s`,
      ].filter(Boolean).join(", ");
      alarms.push({ twin, what: `${who}: guide line LOST — ${response}`, why, kind: "lost" });
    }
    if (row.stalled) {
      alarms.push({ twin, what: `${who}: STALLED — no progress along the path`, why: "", kind: "stalled" });
    }
  }
  const key = alarms.map((a) => `${a.what}|${a.why}`).join(";");
  if (key === renderNavigation.key) return;
  renderNavigation.key = key;
  state.alarms = alarms;
  renderAlarm();
}

// The banner: a fault of the loop, and the navigation's alarms at the instant shown.
function renderAlarm() {
  const box = $("alarm");
  const items = [];
  if (state.fault) items.push({ what: `simulation fault: ${state.fault} — reset to recover`, why: "", kind: "fault" });
  items.push(...state.alarms);
  setHidden(box, !items.length);
  const key = items.map((i) => `${i.kind}|${i.what}|${i.why}`).join(";") + (state.playback ? "|pb" : "");
  if (box.dataset.key === key) return;
  box.dataset.key = key;
  setText(box, "");
  for (const item of items) {
    const line = document.createElement("p");
    line.className = `alarm-${item.kind}`;
    const what = document.createElement("b");
    what.textContent = `⚠ ${item.what}`;
    line.appendChild(what);
    if (item.why) line.append(` (${item.why})`);
    if (state.playback && item.kind !== "fault") line.append(" — in the recording played");
    box.appendChild(line);
  }
  renderHealth();
}

// The latest events up to the instant shown: mode changes, faults, the line, stalls, …
function renderEvents(store, t) {
  const body = document.querySelector("#events tbody");
  const shown = store.marksIn(-Infinity, t).slice(-MAX_EVENT_ROWS).reverse();
  const key = shown.map((m) => `${m.t}|${m.twin}|${m.text}`).join(";");
  if (body.dataset.key === key) return;
  body.dataset.key = key;
  setText(body, "");
  for (const m of shown) {
    const row = body.insertRow();
    row.className = `twin-${m.twin || "main"}${m.level ? ` level-${m.level}` : ""}`;
    row.dataset.kind = m.kind;
    [fmt(m.t, 2), m.twin || "–", m.kind, m.detail ? `${m.text}: ${m.detail}` : m.text]
      .forEach((text) => { row.insertCell().textContent = text; });
  }
}

function renderPaper() {
  const paper = state.preset && PAPER_TABLE3[state.preset];
  setText($("paper-label"), paper ? `paper, ${state.preset}, improved` : "paper (preset paths only)");
  setText($("p-x"), paper ? `${paper.improved[0].toFixed(1)} cm` : "–");
  setText($("p-y"), paper ? `${paper.improved[1].toFixed(1)} cm` : "–");
  setText($("pc-x"), paper ? `${paper.conventional[0].toFixed(1)} cm` : "–");
  setText($("pc-y"), paper ? `${paper.conventional[1].toFixed(1)} cm` : "–");
  setText($("pr-x"), paper ? pct(1 - paper.improved[0] / paper.conventional[0]) : "–");
  setText($("pr-y"), paper ? pct(1 - paper.improved[1] / paper.conventional[1]) : "–");
}

const READOUT = [
  ["heading σ (√P)", (r) => `${fmt(r.heading_sigma_deg, 3)}°`],
  ["innovation", (r) => `${fmt(r.innovation_deg, 3)}°`],
  ["innovation σ (√S)", (r) => `${fmt(r.innovation_sigma_deg, 3)}°`],
  ["drift state", (r) => `${fmt(r.drift_estimate_deg, 3)}°`],
  ["gyro bias (truth)", (r) => `${fmt(r.gyro_bias_dps, 3)} °/s`],
  ["Kp left / right", (r) => `${fmt(r.left_kp, 2)} / ${fmt(r.right_kp, 2)}`],
  ["Ki left / right", (r) => `${fmt(r.left_ki, 3)} / ${fmt(r.right_ki, 3)}`],
  ["Kd left / right", (r) => `${fmt(r.left_kd, 3)} / ${fmt(r.right_kd, 3)}`],
  ["v, ω commanded", (r) => `${fmt(r.v_cmd_m_s, 2)} m/s, ${fmt(r.omega_cmd_rad_s, 2)} rad/s`],
  ["guide line", (r) => lineText(r)],
  ["stalled", (r) => (r.stalled ? "STALLED" : "no")],
];

// A row's guide line in words: its state, what is done about it (a lost line, a fix window's
// standstill), misses and σ.
function lineText(r) {
  const parts = [r.line_state];
  if (r.line_state === "lost" || r.line_response === "standstill") {
    parts.push(RESPONSE_TEXT[r.line_response] || r.line_response);
  }
  if (r.line_state !== "off") {
    if (r.missed_in_row) parts.push(`${r.missed_in_row} missed in a row`);
    parts.push(`σ⊥ ${fmt(r.cross_sigma_mm, 1)} mm`);
  }
  return parts.join(" · ");
}

function renderReadout(main, compare) {
  const body = document.querySelector("#readout tbody");
  if (!body.rows.length) {
    READOUT.forEach(([label]) => {
      const row = body.insertRow();
      const th = document.createElement("th");
      th.textContent = label;
      row.append(th, document.createElement("td"), document.createElement("td"));
    });
  }
  READOUT.forEach(([, text], i) => {
    const row = body.rows[i];
    setText(row.cells[1], main ? text(main) : "–");
    setText(row.cells[2], compare ? text(compare) : "–");
  });
}

function renderNails(store, t) {
  const body = document.querySelector("#nails tbody");
  const shown = store.nailsIn(-Infinity, t).slice(-MAX_NAIL_ROWS).reverse();
  const key = shown.map((n) => `${n.t}|${n.twin}|${n.nail_id}`).join(";");
  if (body.dataset.key === key) return;
  body.dataset.key = key;
  setText(body, "");
  for (const n of shown) {
    const row = body.insertRow();
    row.className = `twin-${n.twin}`;
    [
      fmt(n.t, 2), n.twin, n.nail_id >= 0 ? String(n.nail_id) : "–", n.kind,
      fmt(n.delta_d_mm, 2), fmt(n.correction_mm, 2), fmt(n.heading_fix_deg, 3),
    ].forEach((text) => { row.insertCell().textContent = text; });
  }
}

// What a telemetry frame and the REST API's sim status both say.
// Kept, and drawn with the tables (ten times a second; frames come at 50) unless the loop's
// state changed, which shows at once.
function renderStatus(s) {
  const changed = state.loopState !== s.state;
  state.loopState = s.state;
  state.status = { t_s: s.t_s, speed: s.speed, seed: s.seed };
  if (changed) flushStatus();
}

function flushStatus() {
  const s = state.status;
  if (!s) return;
  setText($("sim-time"), fmt(s.t_s, 2));
  setText($("sim-speed"), fmt(s.speed, 1));
  setText($("sim-seed"), s.seed);
  const speed = $("speed");
  if (document.activeElement !== speed && Number(speed.value) !== s.speed) speed.value = String(s.speed);
  renderHealth();
}

// The sim status (GET /api/sim and the commands' answers) also says the lag and the fault.
function renderSimStatus(s) {
  renderStatus(s);
  flushStatus();
  setText($("sim-lag"), fmt(s.lag_s, 3));
  renderFault(s.fault);
  if (s.scenario) renderScenario(s.scenario);
}

// The scenario box: the scenario's name and where it came from and, for a calibrated one,
// the fit (its id, what it was fitted to, each fitted field with its value in this run).
function renderScenario(sc) {
  const fit = sc.fit;
  const key = JSON.stringify([sc.name, sc.origin, fit ? [fit.id, fit.source, fit.parameters, fit.sigma] : null]);
  if (state.scenarioKey === key) return;
  state.scenarioKey = key;
  setText($("scenario-name"), sc.name);
  setText($("scenario-head"), fit ? `${sc.name} (fit ${fit.id})` : sc.name);
  $("scenario-head").title = `${sc.name}: ${ORIGIN_TEXT[sc.origin] || sc.origin}`;
  setText($("scenario-origin"), ORIGIN_TEXT[sc.origin] || sc.origin);
  $("scenario-box").dataset.origin = sc.origin;
  setHidden($("scenario-fit"), !fit);
  const body = document.querySelector("#scenario-fitted tbody");
  setText(body, "");
  if (!fit) return;

  setText($("scenario-fit-about"), `fitted to ${fit.source} by agv-twin calibrate`);
  setText($("scenario-fit-sigma"), `± is the fit's 1σ uncertainty; the intervals, correlations and residuals are in its calibration.json and report.md (fit ${fit.id}).`);
  for (const name of fit.parameters) {
    const row = body.insertRow();
    row.dataset.field = name;
    row.insertCell().textContent = name;
    row.insertCell().textContent = "…";
  }
  const count = body.rows.length;
  setText($("scenario-fit-summary"), `calibrated: fit ${fit.id}, ${count} field${count === 1 ? "" : "s"} fitted`);
  refreshFitted().catch((err) => showError(err.message));
}

// The values the fitted fields have in the running configuration (GET /api/views/scenario).
async function refreshFitted() {
  if (!state.features.scenarioView) return;
  renderFitted(await api("GET", "/api/views/scenario"));
}

function renderFitted(view) {
  for (const item of view.fitted) {
    const row = document.querySelector(`#scenario-fitted tr[data-field="${CSS.escape(item.name)}"]`);
    if (row) setText(row.cells[1], item.sigma == null ? valueText(item.value) : `${valueText(item.value)} ± ${valueText(item.sigma)}`);
  }
}

function valueText(value) {
  if (typeof value === "number") return Number.isInteger(value) ? String(value) : String(Number(value.toPrecision(6)));
  return value === null || value === undefined ? "–" : String(value);
}

async function refreshScenario() {
  try { renderSimStatus(await api("GET", "/api/sim")); } catch (err) { showError(err.message); }
}

// The badges, the title and the favicon: the loop's state, or that it is not reachable.
function renderHealth() {
  const shown = state.connected ? state.loopState || "connecting" : state.everConnected ? "disconnected" : "connecting";
  const badge = $("loop-state");
  setText(badge, state.connected ? state.loopState || "–" : "stale");
  setClass(badge, `badge ${state.connected ? state.loopState || "" : "stale"}`);
  const conn = $("conn");
  setText(conn, state.connected ? "live" : state.everConnected ? "disconnected" : "connecting…");
  setClass(conn, `badge ${state.connected ? "on" : "off"}`);
  setHidden($("stale"), state.connected || !state.everConnected);
  const alarm = state.alarms.length ? ` · ${state.alarms.map((a) => (a.kind === "lost" ? "LINE LOST" : "STALLED")).join(", ")}` : "";
  const title = `agv-twin — ${shown}${state.playback ? " · playback" : ""}${alarm}`;
  if (document.title !== title) document.title = title;
  setFavicon(state.alarms.length ? "fault" : shown);
}

const FAVICON_COLOURS = { running: "#1f8a4c", paused: "#b7791f", fault: "#c53030" };
function setFavicon(shown) {
  const colour = FAVICON_COLOURS[shown] || "#8a93a5";
  if (setFavicon.colour === colour) return;
  setFavicon.colour = colour;
  const svg = `<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 32 32"><rect x="1" y="1" width="30" height="30" rx="7" fill="#1d2330"/><path d="M5 23 H27" stroke="#8fa1c0" stroke-width="2" stroke-dasharray="3 2"/><rect x="8" y="9" width="16" height="11" rx="2" fill="#4a78b0"/><rect x="6" y="10" width="3" height="9" rx="1" fill="#e6e9ef"/><rect x="23" y="10" width="3" height="9" rx="1" fill="#e6e9ef"/><circle cx="25" cy="6" r="4.5" fill="${colour}"/></svg>`;
  $("favicon").href = `data:image/svg+xml,${encodeURIComponent(svg)}`;
}

function renderFault(reason) {
  const fault = reason || null;
  if (state.fault === fault) return;
  state.fault = fault;
  renderAlarm();
}

function renderDrift(drift) {
  setText($("drift-now"), drift && drift.active
    ? `injected: ${drift.bias_dps} °/s + ${drift.ramp_dps_per_s} °/s²`
    : "no drift injected");
  // The fields show what is injected (0 when nothing is), unless the user is typing there;
  // they follow only when the injected drift changes, so a draft is not overwritten.
  const reported = drift ? `${drift.bias_dps}|${drift.ramp_dps_per_s}` : "0|0";
  if (state.drift === reported) return;
  state.drift = reported;
  for (const [id, value] of [["drift-bias", drift ? drift.bias_dps : 0], ["drift-ramp", drift ? drift.ramp_dps_per_s : 0]]) {
    if (document.activeElement !== $(id)) $(id).value = String(value);
  }
}

function renderPath(path) {
  state.preset = path.preset;
  state.pathRev = path.path_rev;
  setText($("path-name"), `${path.preset || "waypoints"} (${fmt(path.length_m, 2)} m, ${path.nails.length} nails)`);
  $("preset").value = path.preset || "custom";
  renderPaper();
}

function renderCompare(info) {
  state.compare = info;
  const box = $("compare-box");
  if (info === undefined) {
    box.classList.add("unavailable");
    setText($("compare-now"), "this service runs one twin (no /api/compare)");
    return;
  }
  box.classList.remove("unavailable");
  setText($("compare-now"), info
    ? `running: ${info.mode.name} on seed ${info.seed} (caught up ${fmt(info.caught_up_steps / 1000, 1)} s)`
    : "off");
  if (info) $("compare-mode").value = info.mode.name === "improved" ? "improved" : "conventional";
}

// ------------------------------------------------------------------------------ frames

function onTelemetry(frame) {
  if (frame.twin === "main") onMainTelemetry(frame);
  live.addSample(frame.twin, frame.t_s, rowOf(frame));
}

function onMainTelemetry(frame) {
  state.lastSeq = frame.seq;
  if (state.run !== null && frame.run !== state.run) newRun();
  state.run = frame.run;
  renderStatus(frame);
  if (!state.mode || state.mode.name !== frame.mode.name
      || SWITCHES.some((k) => state.mode[k] !== frame.mode[k])) renderMode(frame.mode);
  renderDrift(frame.faults.gyro_drift);
  if (frame.state !== "fault") renderFault(null);
  if (state.pathRev !== null && frame.path_rev !== state.pathRev) refreshPath();
}

// A reset, a path change or a new service: what was shown belongs to another run.
function newRun() {
  live.clear();
  if (!state.playback) cursor.follow();
  renderTimelineState();
}

function onNail(frame) {
  live.addNail(nailOf(frame));
}

function onEvent(frame) {
  onLoopEvent(frame);
  if (frame.kind === "path") refreshPath();
  if (frame.kind === "compare") refreshCompare();
  if (frame.kind === "recording") refreshRecordings();
  if (frame.kind === "scenario") refreshScenario();
  const mark = markOf(frame);
  if (mark) live.addMark(mark);
}

// The loop's health, for the banner: a fault until it recovers.
function onLoopEvent(frame) {
  const d = frame.data;
  if (frame.kind === "loop" && d.state === "fault") renderFault(d.reason || "the twin failed");
  else if (frame.kind === "loop" && d.state === "recovered") renderFault(null);
}

function onHello(frame) {
  renderSimStatus(frame.status);
}

// ---------------------------------------------------------------------------- WebSocket

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const socket = new WebSocket(`${scheme}://${location.host}/ws/telemetry`);
  state.socket = socket;
  socket.addEventListener("open", () => {
    state.backoffMs = 500;
    state.connected = true;
    state.everConnected = true;
    renderHealth();
    refreshAll();
  });
  socket.addEventListener("message", (message) => {
    let frame;
    try { frame = JSON.parse(message.data); } catch { return; }
    if (frame.type === "telemetry") onTelemetry(frame);
    else if (frame.type === "nail") onNail(frame);
    else if (frame.type === "event") onEvent(frame);
    else if (frame.type === "hello") onHello(frame);
    else if (frame.type === "error") showError(`WebSocket: ${frame.detail}`);
  });
  socket.addEventListener("close", () => {
    if (state.socket !== socket) return;
    state.connected = false;
    renderHealth();
    setTimeout(connect, state.backoffMs);
    state.backoffMs = Math.min(state.backoffMs * 2, 4000);
  });
}

// ------------------------------------------------------------------------------ refresh

async function refreshPath() {
  try { renderPath(await api("GET", "/api/path")); } catch (err) { showError(err.message); }
}

async function refreshCompare() {
  if (!state.features.compare) {
    renderCompare(undefined);
    return;
  }
  try { renderCompare(await api("GET", "/api/compare")); } catch (err) { showError(err.message); }
}

// What this service offers beyond the basics (a compare twin, recordings): its OpenAPI paths.
async function refreshFeatures() {
  const paths = (await api("GET", "/openapi.json")).paths || {};
  state.features = {
    compare: "/api/compare" in paths,
    recordings: "/api/recordings" in paths,
    cursor: "/api/views/cursor" in paths,
    scenarioView: "/api/views/scenario" in paths,
  };
}

// Which process answers: its start, from its uptime. Another start means a restart.
async function checkRestart() {
  const health = await api("GET", "/healthz");
  const boot = Date.now() / 1000 - health.loop.uptime_s;
  const restarted = state.boot !== null && Math.abs(boot - state.boot) > RESTART_SLACK_S;
  state.boot = boot;
  if (restarted) {
    state.run = null;
    newRun();
    reloadScene();
  }
}

async function refreshAll() {
  try {
    await checkRestart();
    await refreshFeatures();
    const [presets, mode, sim, faults] = await Promise.all([
      api("GET", "/api/paths"), api("GET", "/api/mode"), api("GET", "/api/sim"), api("GET", "/api/faults"),
    ]);
    const select = $("preset");
    if (select.options.length <= 1) {
      presets.forEach((p) => { const o = document.createElement("option"); o.value = p.name; o.textContent = p.name; select.appendChild(o); });
    }
    renderMode(mode);
    state.scenarioKey = null; // drawn afresh now that the features are known (the fitted values)
    renderSimStatus(sim);
    renderDrift(faults.gyro_drift);
    if (state.run !== null && sim.run !== state.run) newRun();
    state.run = sim.run;
    await refreshPath();
    await refreshCompare();
    await refreshRecordings();
    await setUpScene();
  } catch (err) { showError(err.message); }
}

// --------------------------------------------------------------------------- the scene
// The viser page renders with WebGL; without a GPU that takes this page's time, so it opens in
// its own window unless asked for here. Embedded, it is loaded from the other loopback name
// when there is one (127.0.0.1 ↔ localhost): another site, which Chromium's site isolation
// renders in a process of its own instead of on this page's thread (measured with software
// WebGL on two busy cores, benchmarks/bench_dashboard.py: 13 to 22 chart redraws a second,
// against 0.3 to 3 beside a same-site iframe).
// viser reconnects only while its page has the focus (it checks document.hasFocus(), which an
// iframe lacks), so after a restart of the service the iframe is reloaded.

let sceneUrl = null;
let embedUrl = null;
const OTHER_LOOPBACK_NAME = { "127.0.0.1": "localhost", localhost: "127.0.0.1" };

async function setUpScene() {
  if (sceneUrl) return;
  let url = null;
  try {
    url = (await api("GET", "/api/views")).viser_url;
  } catch (err) { showError(err.message); }
  if (!url) {
    setText($("scene-note"), "This service runs without its 3D scene.");
    $("scene-embed").hidden = true;
    $("viser-link").hidden = true;
    return;
  }
  // The scene's own address names the host it binds; the browser reaches it by ours.
  const target = new URL(url);
  target.hostname = location.hostname;
  sceneUrl = target.toString();
  $("viser-link").href = sceneUrl;
  const embedded = new URL(sceneUrl);
  embedded.hostname = OTHER_LOOPBACK_NAME[location.hostname] || location.hostname;
  embedUrl = embedded.toString();
  const wanted = new URLSearchParams(location.search).get("scene");
  if (wanted === "embed" || prefs.embedScene) embedScene();
}

function embedScene() {
  if (!sceneUrl) return;
  const frame = $("viser");
  frame.hidden = false;
  if (!frame.src) frame.src = embedUrl;
  setText($("scene-embed"), "hide it");
  $("scene-note").hidden = true;
  prefs.embedScene = true;
  savePrefs();
}

function unembedScene() {
  const frame = $("viser");
  frame.removeAttribute("src");
  frame.hidden = true;
  setText($("scene-embed"), "show it here");
  $("scene-note").hidden = false;
  prefs.embedScene = false;
  savePrefs();
}

function reloadScene() {
  const frame = $("viser");
  if (frame.src && embedUrl) frame.src = embedUrl;
}

$("scene-embed").addEventListener("click", () => ($("viser").src ? unembedScene() : embedScene()));

// ------------------------------------------------------------------------------ controls

function number(id, label) {
  const text = $(id).value.trim();
  const value = Number(text);
  if (text === "" || !Number.isFinite(value)) throw new ApiError(`${label}: "${text}" is not a number`);
  return value;
}

$("mode-toggle").addEventListener("click", act(async () => {
  const next = state.mode && state.mode.name === "improved" ? "conventional" : "improved";
  renderMode(await api("PUT", "/api/mode", { mode: next }));
}));
SWITCHES.forEach((key) => {
  $(`sw-${key}`).addEventListener("change", act(async () => {
    state.modeChanges += 1;
    let answer = null;
    try {
      answer = await api("PUT", "/api/mode", { [key]: $(`sw-${key}`).checked });
    } finally {
      state.modeChanges -= 1;
      // The answer, or on a failure the twin's mode as last known: the switch goes back.
      const shown = answer || state.mode;
      if (shown) renderMode(shown);
    }
  }));
});
$("btn-pause").addEventListener("click", act(async () => renderSimStatus(await api("POST", "/api/sim/pause"))));
$("btn-resume").addEventListener("click", act(async () => renderSimStatus(await api("POST", "/api/sim/resume"))));
$("btn-step").addEventListener("click", act(async () => renderSimStatus(await api("POST", "/api/sim/step", { steps: 20 }))));
$("form-reset").addEventListener("submit", act(async () => {
  const text = $("reset-seed").value.trim();
  const body = text === "" ? {} : { seed: /^\d+$/.test(text) ? Number(text) : text };
  renderSimStatus(await api("POST", "/api/sim/reset", body));
}));
$("form-speed").addEventListener("submit", act(async () => {
  renderSimStatus(await api("PUT", "/api/sim/speed", { speed: number("speed", "speed factor") }));
  $("speed").blur();
}));
$("form-preset").addEventListener("submit", act(async () => {
  renderPath(await api("PUT", "/api/path", { preset: $("preset").value }));
}));
$("form-waypoints").addEventListener("submit", act(async () => {
  // The text goes to the API as it stands, so the API's own validation speaks for bad points.
  const waypoints = $("waypoints").value.split("\n").map((line) => line.trim()).filter(Boolean)
    .map((line) => line.split(/[\s,;]+/).map((part) => (part === "" ? null : Number(part))));
  if (waypoints.some((p) => p.some((v) => v === null || Number.isNaN(v)))) {
    throw new ApiError("waypoints: every line must hold two numbers, x and y in metres");
  }
  const body = { waypoints, closed: $("wp-closed").checked };
  const spacing = $("wp-spacing").value.trim();
  if (spacing !== "") body.nail_spacing_m = number("wp-spacing", "nail spacing");
  renderPath(await api("PUT", "/api/path", body));
}));
$("form-drift").addEventListener("submit", act(async () => {
  const faults = await api("PUT", "/api/faults/gyro-drift", {
    bias_dps: number("drift-bias", "bias"), ramp_dps_per_s: number("drift-ramp", "ramp"),
  });
  renderDrift(faults.gyro_drift);
}));
$("btn-clear-drift").addEventListener("click", act(async () => {
  renderDrift((await api("DELETE", "/api/faults/gyro-drift")).gyro_drift);
}));
$("compare-start").addEventListener("click", act(async () => {
  renderCompare(await api("PUT", "/api/compare", { mode: $("compare-mode").value }));
}));
$("compare-stop").addEventListener("click", act(async () => {
  renderCompare(await api("DELETE", "/api/compare"));
}));

// -------------------------------------------------------------------------- recordings

async function refreshRecordings() {
  if (!state.features.recordings) {
    $("recordings-box").classList.add("unavailable");
    setText($("rec-now"), "this service does not record");
    return;
  }
  const list = await api("GET", "/api/recordings");
  $("recordings-box").classList.remove("unavailable");
  state.recordings = list.recordings || [];
  const current = state.recordings.find((r) => r.state === "recording");
  state.recording = current ? current.id : null;
  setText($("rec-now"), current ? `recording ${current.id}…` : `${state.recordings.length} kept`);
  renderRecordings();
}

function renderRecordings() {
  const list = $("recordings");
  setText(list, "");
  for (const rec of [...state.recordings].reverse()) {
    const item = document.createElement("li");
    item.dataset.id = rec.id;
    item.dataset.state = rec.state;
    const name = document.createElement("b");
    name.textContent = rec.id;
    const span = rec.end_t_s === null ? `${fmt(rec.start_t_s, 1)} s →` : `${fmt(rec.start_t_s, 1)}–${fmt(rec.end_t_s, 1)} s`;
    const about = document.createElement("span");
    about.className = "muted";
    about.textContent = ` ${rec.state} · ${span} · ${sizeText(rec.size_bytes)} `;
    item.append(name, about);
    if (rec.state === "finished" || rec.state === "incomplete") {
      const play = document.createElement("button");
      play.type = "button";
      play.className = "rec-open";
      play.textContent = "play";
      play.addEventListener("click", act(() => openRecording(rec)));
      const download = document.createElement("a");
      download.className = "rec-download";
      download.href = `/api/recordings/${encodeURIComponent(rec.id)}`;
      download.download = rec.file || `${rec.id}.mcap`;
      download.textContent = "download .mcap";
      item.append(play, " ", download);
    }
    list.appendChild(item);
  }
}

function sizeText(bytes) {
  if (!Number.isFinite(bytes)) return "–";
  return bytes >= 1e6 ? `${(bytes / 1e6).toFixed(1)} MB` : `${(bytes / 1e3).toFixed(0)} kB`;
}

$("rec-start").addEventListener("click", act(async () => {
  await api("POST", "/api/recordings");
  await refreshRecordings();
}));
$("rec-stop").addEventListener("click", act(async () => {
  if (!state.recording) await refreshRecordings();
  if (!state.recording) throw new ApiError("no recording is being written");
  await api("POST", `/api/recordings/${encodeURIComponent(state.recording)}/stop`);
  await refreshRecordings();
}));

// ---------------------------------------------------------------------------- playback
// A recording's frames are fetched a span at a time: what the cursor shows, and a lookahead
// that grows with the playback speed. The store holds one contiguous loaded span.

function addRecorded(item) {
  const frame = item.frame;
  const store = state.playback.store;
  if (frame.type === "telemetry") store.addSample(frame.twin, item.time_s, rowOf(frame));
  else if (frame.type === "nail") store.addNail({ ...nailOf(frame), t: item.time_s });
  else if (frame.type === "event") addRecordedMark(markOf(frame), item.time_s);
}

function addRecordedMark(mark, time) {
  if (mark) state.playback.store.addMark({ ...mark, t: time });
}

async function openRecording(rec) {
  const start = rec.start_t_s, end = rec.end_t_s;
  if (!Number.isFinite(start) || !Number.isFinite(end)) throw new ApiError(`recording ${rec.id} has no span yet`);
  state.playback = { id: rec.id, start, end, store: new Store(), from: start, to: start, loading: null, lastRun: null };
  sceneCursor.refused = null;
  const span = Number($("tl-span").value);
  cursor.seek(start);
  cursor.play();
  renderTimelineState();
  renderHealth();
  await loadSpan(start, Math.min(end, start + span + lookahead()));
}

function closeRecording() {
  state.playback = null;
  releaseSceneCursor();
  cursor.follow();
  renderTimelineState();
  renderHealth();
}

const lookahead = () => Math.max(20, 10 * cursor.speed);

// Keeps [t − span, t + lookahead] loaded: [pb.from, pb.to) is what the store holds; a seek
// outside it starts the store afresh.
function loadAround(t) {
  const pb = state.playback;
  if (!pb || pb.loading || !Number.isFinite(t)) return;
  const span = Number($("tl-span").value);
  const want0 = Math.max(pb.start, t - span), want1 = Math.min(pb.end, t + lookahead());
  if (want0 >= pb.from - 1e-9 && want1 <= pb.to + 1e-9) return;
  if (want0 < pb.from - 1e-9 || want0 > pb.to) {
    pb.store.clear();
    pb.from = pb.to = want0;
  }
  if (t - span > pb.from + 120) { // keep memory bounded
    pb.from = t - span - 60;
    pb.store.trim(pb.from);
  }
  loadSpan(pb.to, Math.min(pb.end, t + 2 * lookahead())).catch((err) => showError(err.message));
}

async function loadSpan(from, to) {
  const pb = state.playback;
  if (!pb || pb.loading || !(to > from)) return;
  const id = pb.id;
  pb.loading = (async () => {
    let next = from;
    while (next !== null && next < to) {
      const query = `from_s=${next}&to_s=${to}&limit=${PAGE_FRAMES}`;
      const page = await api("GET", `/api/recordings/${encodeURIComponent(id)}/frames?${query}`);
      if (state.playback !== pb) return; // another recording, or live, meanwhile
      (page.frames || []).forEach(addRecorded);
      next = page.truncated ? page.next_from_s : null;
      pb.to = next === null ? to : next;
    }
  })();
  try { await pb.loading; } finally { pb.loading = null; }
}

// ------------------------------------------------------------------------------ timeline

function renderTimelineState() {
  renderAlarm(); // it says whether its alarms are the recording's
  setText($("tl-play"), cursor.playing ? "pause" : "play");
  setText($("tl-live"), state.playback ? "back to live" : "live");
  $("tl-live").disabled = !state.playback && cursor.following;
  const source = $("source");
  setHidden(source, !state.playback && cursor.following);
  setText(source, state.playback ? `playback: ${state.playback.id}` : "scroll-back");
}

$("tl-play").addEventListener("click", () => {
  if (cursor.playing) cursor.pause(); else cursor.play();
  renderTimelineState();
});
$("tl-live").addEventListener("click", () => {
  if (state.playback) closeRecording(); else cursor.follow();
  renderTimelineState();
});
$("tl-seek").addEventListener("input", () => {
  cursor.seek(Number($("tl-seek").value));
  renderTimelineState();
});
$("tl-speed").addEventListener("change", () => cursor.setSpeed(Number($("tl-speed").value)));
for (const id of ["tl-span", "scale-heading", "scale-xtrack"]) {
  if (prefs[id] && [...$(id).options].some((o) => o.value === prefs[id])) $(id).value = prefs[id];
  $(id).addEventListener("change", () => { prefs[id] = $(id).value; savePrefs(); });
}

// ---------------------------------------------------------------------------------- CSV

(function buildCsvFields() {
  const chosen = new Set(prefs.csvFields || CSV_DEFAULT);
  const box = $("csv-fields");
  let group = null;
  for (const [key, label, name] of FIELDS) {
    if (name !== group) {
      group = name;
      const heading = document.createElement("b");
      heading.textContent = name;
      box.appendChild(heading);
    }
    const item = document.createElement("label");
    const input = document.createElement("input");
    input.type = "checkbox";
    input.value = key;
    input.checked = chosen.has(key);
    input.addEventListener("change", () => {
      prefs.csvFields = [...box.querySelectorAll("input:checked")].map((i) => i.value);
      savePrefs();
    });
    item.append(input, ` ${label}`);
    box.appendChild(item);
  }
})();

$("csv-export").addEventListener("click", act(async () => {
  const fields = [...document.querySelectorAll("#csv-fields input:checked")].map((i) => i.value);
  if (!fields.length) throw new ApiError("CSV: choose at least one field");
  const store = viewStore();
  const shown = shownSpan(store, cursorNow(store).t);
  const t0 = shown.t0, t1 = shown.now;
  if (!Number.isFinite(t1)) throw new ApiError("CSV: nothing to export yet");
  const text = csvOf(store, fields, t0, t1);
  const source = state.playback ? `recording-${state.playback.id}` : `run-${state.run}`;
  const link = document.createElement("a");
  link.href = URL.createObjectURL(new Blob([text], { type: "text/csv" }));
  link.download = `agv-twin-${source}-${t0.toFixed(2)}-${t1.toFixed(2)}s.csv`;
  document.body.appendChild(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(link.href), 10000);
}));

renderTimelineState();
renderHealth();
setInterval(() => { if (state.connected && state.features.recordings) refreshRecordings().catch(() => {}); }, 5000);
connect();
