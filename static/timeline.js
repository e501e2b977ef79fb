// What the dashboard remembers of a run, and the time cursor every view reads.
//
// A Track holds one twin's samples in time order (one row of numbers per telemetry frame);
// the Store holds a track per twin, the nail readings and the marks (mode changes, runs,
// events) on the same time axis. Live, the time axis is the run's simulated time and the
// store keeps the last SCROLLBACK_ROWS samples per twin; a recording's axis is its own
// timeline (runs laid end to end). The Cursor says which instant the views show: the newest
// (following live), or one the user chose, which plays forward at a speed.
"use strict";

const SCROLLBACK_ROWS = 15000; // five minutes of 50 Hz frames per twin
const TRIM_ROWS = 1500; // dropped together, so that trimming is rare

class Track {
  constructor() {
    this.t = [];
    this.rows = [];
  }

  get length() { return this.t.length; }
  get first() { return this.t.length ? this.t[0] : NaN; }
  get last() { return this.t.length ? this.t[this.t.length - 1] : NaN; }

  // Appends a sample; one at the instant of the last replaces it (a paused run keeps sending
  // its one instant, with what changed in it); an earlier one is ignored.
  push(t, row) {
    const n = this.t.length;
    if (n && t < this.t[n - 1]) return false;
    if (n && t === this.t[n - 1]) {
      this.rows[n - 1] = row;
      return true;
    }
    this.t.push(t);
    this.rows.push(row);
    return true;
  }

  // Index of the last sample at or before t (-1 if none).
  indexAt(t) {
    const ts = this.t;
    let lo = 0, hi = ts.length - 1, found = -1;
    while (lo <= hi) {
      const mid = (lo + hi) >> 1;
      if (ts[mid] <= t) { found = mid; lo = mid + 1; } else hi = mid - 1;
    }
    return found;
  }

  // [first, end) of the samples in [t0, t1].
  span(t0, t1) {
    const end = this.indexAt(t1) + 1;
    let start = this.indexAt(t0);
    if (start < 0 || this.t[start] < t0) start += 1;
    return [Math.max(0, start), Math.max(0, end)];
  }

  rowAt(t) {
    const i = this.indexAt(t);
    return i >= 0 ? this.rows[i] : null;
  }

  dropBefore(count) {
    this.t.splice(0, count);
    this.rows.splice(0, count);
  }
}

class Store {
  constructor() {
    this.clear();
  }

  clear() {
    this.tracks = {};
    this.nails = [];
    this.marks = [];
    this.version = (this.version || 0) + 1; // any change the views must redraw for
  }

  track(twin) {
    if (!this.tracks[twin]) this.tracks[twin] = new Track();
    return this.tracks[twin];
  }

  twins() {
    return Object.keys(this.tracks).filter((name) => this.tracks[name].length);
  }

  get t0() {
    let t = Infinity;
    for (const track of Object.values(this.tracks)) if (track.length) t = Math.min(t, track.first);
    return t;
  }

  get t1() {
    let t = -Infinity;
    for (const track of Object.values(this.tracks)) if (track.length) t = Math.max(t, track.last);
    return t;
  }

  addSample(twin, t, row) {
    const track = this.track(twin);
    const previous = track.length ? track.rows[track.length - 1] : null;
    if (!track.push(t, row)) return;
    if (previous && previous.mode !== row.mode) {
      this.addMark({ t, twin, kind: "mode", text: `${twin}: ${row.mode}` });
    }
    if (track.length > SCROLLBACK_ROWS + TRIM_ROWS) this.trim(track.t[TRIM_ROWS]);
    this.version += 1;
  }

  addNail(nail) {
    this.nails.push(nail);
    this.version += 1;
  }

  addMark(mark) {
    this.marks.push(mark);
    this.version += 1;
  }

  // Forget everything before t (the oldest samples, readings and marks).
  trim(t) {
    for (const track of Object.values(this.tracks)) {
      const [start] = track.span(t, Infinity);
      if (start > 0) track.dropBefore(start);
    }
    this.nails = this.nails.filter((n) => n.t >= t);
    this.marks = this.marks.filter((m) => m.t >= t);
    this.version += 1;
  }

  nailsIn(t0, t1) {
    return this.nails.filter((n) => n.t >= t0 && n.t <= t1);
  }

  marksIn(t0, t1) {
    return this.marks.filter((m) => m.t >= t0 && m.t <= t1);
  }
}

// Which instant the views show. Following, it is the newest sample; otherwise the user's
// choice, which advances by `speed` simulated seconds per wall second while playing.
class Cursor {
  constructor() {
    this.following = true;
    this.playing = true;
    this.speed = 1;
    this.t = NaN;
    this.anchorWall = performance.now();
    this.anchorT = NaN;
  }

  follow() {
    this.following = true;
    this.playing = true;
  }

  seek(t) {
    this.following = false;
    this.t = t;
    this.anchor();
  }

  play() {
    this.playing = true;
    this.anchor();
  }

  pause() {
    this.playing = false;
    this.following = false;
  }

  setSpeed(speed) {
    this.speed = speed;
    this.anchor();
  }

  anchor() {
    this.anchorWall = performance.now();
    this.anchorT = this.t;
  }

  // The instant to show now, within [t0, t1]; `end` says the cursor ran into t1.
  now(t0, t1) {
    if (!Number.isFinite(t1)) return { t: NaN, end: false };
    if (this.following) {
      this.t = t1;
      return { t: t1, end: true };
    }
    if (this.playing && Number.isFinite(this.anchorT)) {
      this.t = this.anchorT + ((performance.now() - this.anchorWall) / 1000) * this.speed;
    }
    if (!Number.isFinite(this.t)) this.t = t1;
    const end = this.t >= t1;
    this.t = Math.min(Math.max(this.t, t0), t1);
    return { t: this.t, end };
  }
}

// ---------------------------------------------------------------------------------- CSV

// A CSV of the chosen fields of every twin's samples in [t0, t1]: one row per sample, the
// time and the twin first. Numbers as they are (full precision), NaN as an empty cell.
function csvOf(store, fields, t0, t1) {
  const lines = [["time_s", "twin", ...fields].join(",")];
  for (const twin of store.twins()) {
    const track = store.tracks[twin];
    const [start, end] = track.span(t0, t1);
    for (let i = start; i < end; i++) {
      const row = track.rows[i];
      const cells = fields.map((key) => csvCell(row[key]));
      lines.push([String(track.t[i]), twin, ...cells].join(","));
    }
  }
  return lines.join("\n") + "\n";
}

function csvCell(value) {
  if (value === null || value === undefined) return "";
  if (typeof value === "number") return Number.isFinite(value) ? String(value) : "";
  if (typeof value === "boolean") return value ? "1" : "0";
  const text = String(value);
  return /[",\n]/.test(text) ? `"${text.replace(/"/g, '""')}"` : text;
}

window.Track = Track;
window.Store = Store;
window.Cursor = Cursor;
window.csvOf = csvOf;
