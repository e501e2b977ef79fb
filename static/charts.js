// Time charts on a canvas, drawn from the Store over the span the cursor shows.
// No library: the dashboard loads nothing from outside the service.
//
// A chart draws its series (a field of one twin's rows), bands (a centre field ± k·σ field),
// the nail readings as ticks on the time axis and the marks (mode changes, events) as dashed
// lines, coloured by their level (the navigation's alarms red, warnings amber, recoveries
// green). Its vertical scale is fixed (±half-range) or fitted to what is shown. A span with
// more samples than the canvas has pixel columns is drawn decimated: per column, the line
// from the column's first value through its minimum and maximum to its last, which keeps
// every spike a pixel wide instead of skipping it.
"use strict";

const NAIL_COLOURS = {
  read: "#b7791f", ambiguous: "#d69e2e", clipped: "#dd6b20", unmatched: "#9f40c0", missed: "#c53030",
};
const MARK_COLOUR = "#4a5568";
// A mark's colour by its level: the navigation's alarms red, warnings amber, recoveries green.
const MARK_COLOURS = { alarm: "#c53030", warn: "#b7791f", ok: "#1f8a4c" };
const PLOT = { left: 52, right: 10, top: 8, bottom: 30 };

class TimeChart {
  // series: [{twin, key, color, dash, width, fit, when}] (fit: false leaves a series out of
  // the fitted scale: drawn clipped, its value written at the edge it leaves by; when: a field
  // that must be true for a sample to be drawn, or none);
  // bands: [{twin, centre (a field, or null for 0), sigma, color, k: [multiples of σ], when
  // (a field that must be true for the band to show, or none)}]
  constructor(canvas, { series, bands = [], scale = () => null, labels = false }) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.series = series;
    this.bands = bands;
    this.scale = scale; // () => half-range, or null for a fitted scale
    this.labels = labels; // write the marks' text
    this.drawn = null; // what the last drawing showed, to skip an identical one
  }

  // Sizes the backing store to the canvas's laid-out width (crisp on any screen). The width
  // comes from a ResizeObserver: reading it from the layout on every frame would force one.
  fit() {
    if (!this.observer) {
      this.observer = new ResizeObserver((entries) => {
        for (const entry of entries) this.layoutWidth = entry.contentRect.width;
      });
      this.observer.observe(this.canvas);
      this.layoutWidth = this.canvas.clientWidth;
    }
    const ratio = Math.min(window.devicePixelRatio || 1, 2);
    const cssWidth = Math.max(120, Math.round(this.layoutWidth || 600));
    const cssHeight = Number(this.canvas.getAttribute("height"));
    if (this.cssWidth !== cssWidth || this.ratio !== ratio) {
      this.cssWidth = cssWidth;
      this.cssHeight = cssHeight;
      this.ratio = ratio;
      this.canvas.width = Math.round(cssWidth * ratio);
      this.canvas.height = Math.round(cssHeight * ratio);
      this.canvas.style.height = `${cssHeight}px`;
      this.drawn = null;
    }
  }

  // view: {store, t0, t1, now, version}: the axis spans [t0, t1]; what is drawn ends at now
  // (the cursor), marked with a line when it is short of t1.
  draw(view) {
    this.fit();
    const key = `${view.version}|${view.t0}|${view.t1}|${view.now}|${this.scale()}`;
    if (this.drawn === key) return false;
    this.drawn = key;
    const { ctx } = this;
    const w = this.cssWidth, h = this.cssHeight;
    ctx.setTransform(this.ratio, 0, 0, this.ratio, 0, 0);
    ctx.clearRect(0, 0, w, h);
    ctx.font = "11px system-ui, sans-serif";
    const { store, t0, t1 } = view;
    const now = Math.min(Number.isFinite(view.now) ? view.now : t1, t1);
    if (!(t1 > t0)) {
      ctx.fillStyle = "#6b7385";
      ctx.fillText("waiting for telemetry…", PLOT.left, h / 2);
      return true;
    }
    const plotW = w - PLOT.left - PLOT.right, plotH = h - PLOT.top - PLOT.bottom;
    const [lo, hi] = this.range(store, t0, now);
    const x = (t) => PLOT.left + ((t - t0) / (t1 - t0)) * plotW;
    const y = (v) => PLOT.top + (1 - (v - lo) / (hi - lo)) * plotH;
    this.grid(ctx, lo, hi, t0, t1, x, y, w);
    ctx.save();
    ctx.beginPath();
    ctx.rect(PLOT.left, PLOT.top, plotW, plotH);
    ctx.clip();
    for (const band of this.bands) this.band(ctx, store, band, t0, now, x, y, plotW);
    for (const s of this.series) this.line(ctx, store, s, t0, now, x, y, plotW);
    ctx.restore();
    const labelsAt = this.offScale(ctx, store, t0, now, lo, hi, w, plotH);
    this.markers(ctx, store, t0, now, x, plotH, w, labelsAt);
    if (now < t1 - 1e-9) {
      const xx = Math.round(x(now)) + 0.5;
      ctx.strokeStyle = "#1d2330"; ctx.lineWidth = 1;
      ctx.beginPath(); ctx.moveTo(xx, PLOT.top); ctx.lineTo(xx, PLOT.top + plotH); ctx.stroke();
    }
    return true;
  }

  // A series whose latest shown value lies outside the scale: its value, at that edge.
  // Returns the height below those written at the top, where the marks' labels can go.
  offScale(ctx, store, t0, t1, lo, hi, w, plotH) {
    let above = PLOT.top + 10, below = PLOT.top + plotH - 4;
    for (const s of this.series) {
      const track = store.tracks[s.twin];
      if (!track) continue;
      const i = track.indexAt(t1);
      if (i < 0 || track.t[i] < t0 || (s.when && !track.rows[i][s.when])) continue;
      const v = track.rows[i][s.key];
      if (!Number.isFinite(v) || (v >= lo && v <= hi)) continue;
      const text = `${v > hi ? "▲" : "▼"} ${formatTick(v, Math.abs(v) / 100)}`;
      ctx.font = "bold 11px system-ui, sans-serif";
      ctx.fillStyle = s.color;
      const tw = ctx.measureText(text).width;
      ctx.fillText(text, w - PLOT.right - tw - 2, v > hi ? above : below);
      if (v > hi) above += 12; else below -= 12;
      ctx.font = "11px system-ui, sans-serif";
    }
    return above;
  }

  // The vertical range: the fixed one, or what the shown samples span (with a margin).
  range(store, t0, t1) {
    const half = this.scale();
    if (half) return [-half, half];
    let lo = Infinity, hi = -Infinity;
    const take = (v) => { if (Number.isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; } };
    for (const s of this.series) {
      const track = store.tracks[s.twin];
      if (!track || s.fit === false) continue;
      const [start, end] = track.span(t0, t1);
      for (let i = start; i < end; i++) {
        if (!s.when || track.rows[i][s.when]) take(track.rows[i][s.key]);
      }
    }
    for (const b of this.bands) {
      const track = store.tracks[b.twin];
      if (!track) continue;
      const [start, end] = track.span(t0, t1);
      const k = Math.max(...b.k);
      for (let i = start; i < end; i++) {
        const row = track.rows[i];
        if (b.when && !row[b.when]) continue;
        const c = b.centre ? row[b.centre] : 0;
        take(c + k * row[b.sigma]);
        take(c - k * row[b.sigma]);
      }
    }
    if (!Number.isFinite(lo)) { lo = -1; hi = 1; }
    if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
    const pad = 0.08 * (hi - lo);
    return [lo - pad, hi + pad];
  }

  grid(ctx, lo, hi, t0, t1, x, y, w) {
    ctx.strokeStyle = "#e2e6ee"; ctx.fillStyle = "#6b7385"; ctx.lineWidth = 1;
    const step = niceStep((hi - lo) / 4);
    for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-12; v += step) {
      const yy = Math.round(y(v)) + 0.5;
      ctx.strokeStyle = Math.abs(v) < step / 1e6 ? "#b9c0cc" : "#e2e6ee";
      ctx.beginPath(); ctx.moveTo(PLOT.left, yy); ctx.lineTo(w - PLOT.right, yy); ctx.stroke();
      ctx.fillText(formatTick(v, step), 2, yy + 4);
    }
    const tStep = niceStep((t1 - t0) / 5);
    ctx.fillStyle = "#6b7385";
    const base = this.cssHeight - 3;
    for (let t = Math.ceil(t0 / tStep) * tStep; t <= t1 + 1e-9; t += tStep) {
      const xx = x(t);
      if (xx > w - PLOT.right - 20) continue;
      ctx.fillText(`${formatTick(t, tStep)}`, xx - 8, base);
    }
    ctx.fillText("s", w - PLOT.right - 6, base);
  }

  band(ctx, store, band, t0, t1, x, y, plotW) {
    const track = store.tracks[band.twin];
    if (!track) return;
    const [start, end] = track.span(t0, t1);
    if (end - start < 2) return;
    const stride = Math.max(1, Math.floor((end - start) / plotW));
    const sorted = [...band.k].sort((a, b) => b - a);
    sorted.forEach((k, n) => {
      ctx.fillStyle = band.color;
      ctx.globalAlpha = n === sorted.length - 1 ? 0.28 : 0.14;
      let open = false;
      const upper = [];
      const flush = () => {
        if (!upper.length) return;
        ctx.beginPath();
        upper.forEach(([px, hiY], i) => (i ? ctx.lineTo(px, hiY) : ctx.moveTo(px, hiY)));
        for (let i = upper.length - 1; i >= 0; i--) ctx.lineTo(upper[i][0], upper[i][2]);
        ctx.closePath(); ctx.fill();
        upper.length = 0;
      };
      for (let i = start; i < end; i += stride) {
        const row = track.rows[i];
        const c = band.centre ? row[band.centre] : 0, s = row[band.sigma];
        const shown = Number.isFinite(c) && Number.isFinite(s) && (!band.when || row[band.when]);
        if (!shown) { if (open) flush(); open = false; continue; }
        upper.push([x(track.t[i]), y(c + k * s), y(c - k * s)]);
        open = true;
      }
      flush();
    });
    ctx.globalAlpha = 1;
  }

  line(ctx, store, s, t0, t1, x, y, plotW) {
    const track = store.tracks[s.twin];
    if (!track) return;
    const [start, end] = track.span(t0, t1);
    if (end - start < 1) return;
    ctx.strokeStyle = s.color;
    ctx.lineWidth = s.width || 1.6;
    ctx.setLineDash(s.dash || []);
    ctx.beginPath();
    const { t, rows } = track;
    // A sample the series does not show breaks the line, as a missing value does.
    const value = s.when ? (row) => (row[s.when] ? row[s.key] : NaN) : (row) => row[s.key];
    if (end - start <= 2 * plotW) {
      let pen = false;
      for (let i = start; i < end; i++) {
        const v = value(rows[i]);
        if (!Number.isFinite(v)) { pen = false; continue; }
        const px = x(t[i]), py = y(v);
        if (pen) ctx.lineTo(px, py); else ctx.moveTo(px, py);
        pen = true;
      }
    } else {
      // Decimated: per pixel column, first → min → max → last.
      let column = -1, first = NaN, last = NaN, min = Infinity, max = -Infinity, pen = false;
      const emit = () => {
        if (column < 0 || !Number.isFinite(first)) return;
        const px = PLOT.left + column + 0.5;
        if (pen) ctx.lineTo(px, y(first)); else ctx.moveTo(px, y(first));
        ctx.lineTo(px, y(min)); ctx.lineTo(px, y(max)); ctx.lineTo(px, y(last));
        pen = true;
      };
      for (let i = start; i < end; i++) {
        const v = value(rows[i]);
        const c = Math.floor(x(t[i]) - PLOT.left);
        if (c !== column) {
          emit();
          column = c; first = NaN; last = NaN; min = Infinity; max = -Infinity;
        }
        if (!Number.isFinite(v)) { emit(); pen = false; column = -1; continue; }
        if (!Number.isFinite(first)) first = v;
        last = v;
        if (v < min) min = v;
        if (v > max) max = v;
      }
      emit();
    }
    ctx.stroke();
    ctx.setLineDash([]);
  }

  markers(ctx, store, t0, t1, x, plotH, w, labelsAt = PLOT.top + 10) {
    const axis = PLOT.top + plotH;
    const rows = []; // per row of labels, where its last label ends
    for (const mark of store.marksIn(t0, t1)) {
      const xx = Math.round(x(mark.t)) + 0.5;
      const colour = MARK_COLOURS[mark.level] || MARK_COLOUR;
      ctx.strokeStyle = colour; ctx.lineWidth = mark.level === "alarm" ? 2 : 1; ctx.setLineDash([3, 3]);
      ctx.beginPath(); ctx.moveTo(xx, PLOT.top); ctx.lineTo(xx, axis); ctx.stroke();
      ctx.setLineDash([]);
      if (this.labels) {
        ctx.fillStyle = colour;
        const text = mark.text;
        const tw = ctx.measureText(text).width;
        // Right of its line, or left of it where the plot ends; on the first row where it
        // clears the labels before it (marks a moment apart would write over each other).
        const tx = Math.max(PLOT.left, xx + 3 + tw <= w - PLOT.right ? xx + 3 : xx - 3 - tw);
        let row = rows.findIndex((end) => tx > end + 4);
        if (row < 0) row = rows.length < 3 ? rows.length : 0;
        rows[row] = tx + tw;
        ctx.fillText(text, tx, labelsAt + 12 * row);
      }
    }
    for (const nail of store.nailsIn(t0, t1)) {
      const xx = x(nail.t);
      const below = nail.twin !== "main";
      ctx.fillStyle = NAIL_COLOURS[nail.kind] || NAIL_COLOURS.read;
      ctx.beginPath();
      if (below) {
        ctx.moveTo(xx, axis + 2); ctx.lineTo(xx - 4, axis + 9); ctx.lineTo(xx + 4, axis + 9);
      } else {
        ctx.moveTo(xx, axis - 7); ctx.lineTo(xx - 4, axis); ctx.lineTo(xx + 4, axis);
      }
      ctx.closePath(); ctx.fill();
    }
  }
}

function niceStep(raw) {
  if (!(raw > 0) || !Number.isFinite(raw)) return 1;
  const power = 10 ** Math.floor(Math.log10(raw));
  const unit = raw / power;
  return (unit <= 1 ? 1 : unit <= 2 ? 2 : unit <= 5 ? 5 : 10) * power;
}

function formatTick(v, step) {
  const digits = Math.max(0, Math.min(4, -Math.floor(Math.log10(step) + 1e-9)));
  const text = v.toFixed(digits);
  return text === `-${(0).toFixed(digits)}` ? (0).toFixed(digits) : text;
}

window.TimeChart = TimeChart;
window.NAIL_COLOURS = NAIL_COLOURS;
