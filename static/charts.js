// Strip charts on a canvas: a few series over a sliding window of simulated time.
// No library: the dashboard loads nothing from outside the service.
"use strict";

class StripChart {
  constructor(canvas, series, { windowS = 20, unit = "" } = {}) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.series = series; // [{name, color}]
    this.windowS = windowS;
    this.unit = unit;
    this.t = [];
    this.values = series.map(() => []);
    this.dirty = true;
  }

  push(t, values) {
    if (this.t.length && t < this.t[this.t.length - 1]) this.clear(); // a reset went back in time
    this.t.push(t);
    values.forEach((v, i) => this.values[i].push(v));
    const start = t - this.windowS;
    let drop = 0;
    while (drop < this.t.length && this.t[drop] < start) drop++;
    if (drop) {
      this.t.splice(0, drop);
      this.values.forEach((arr) => arr.splice(0, drop));
    }
    this.dirty = true;
  }

  clear() {
    this.t = [];
    this.values = this.series.map(() => []);
    this.dirty = true;
  }

  draw() {
    if (!this.dirty) return;
    this.dirty = false;
    const { ctx, canvas } = this;
    const w = canvas.width, h = canvas.height, left = 46, bottom = 18, top = 14;
    ctx.clearRect(0, 0, w, h);
    ctx.font = "11px system-ui, sans-serif";
    if (this.t.length < 2) {
      ctx.fillStyle = "#6b7385";
      ctx.fillText("waiting for telemetry…", left, h / 2);
      return;
    }
    let lo = Infinity, hi = -Infinity;
    for (const arr of this.values) for (const v of arr) if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    if (!Number.isFinite(lo)) { lo = -1; hi = 1; }
    if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
    const pad = 0.08 * (hi - lo);
    lo -= pad; hi += pad;
    const t1 = this.t[this.t.length - 1], t0 = Math.max(this.t[0], t1 - this.windowS);
    const x = (t) => left + ((t - t0) / Math.max(t1 - t0, 1e-9)) * (w - left - 8);
    const y = (v) => top + (1 - (v - lo) / (hi - lo)) * (h - top - bottom);
    ctx.strokeStyle = "#d9dde5"; ctx.fillStyle = "#6b7385"; ctx.lineWidth = 1;
    for (let i = 0; i <= 4; i++) {
      const v = lo + (i / 4) * (hi - lo), yy = y(v);
      ctx.beginPath(); ctx.moveTo(left, yy); ctx.lineTo(w - 8, yy); ctx.stroke();
      ctx.fillText(formatTick(v), 2, yy + 4);
    }
    ctx.fillText(`${t0.toFixed(1)} s`, left, h - 4);
    ctx.fillText(`${t1.toFixed(1)} s`, w - 52, h - 4);
    this.series.forEach((s, i) => {
      const arr = this.values[i];
      ctx.strokeStyle = s.color; ctx.lineWidth = 1.6; ctx.beginPath();
      let pen = false;
      for (let k = 0; k < arr.length; k++) {
        if (!Number.isFinite(arr[k])) { pen = false; continue; }
        const px = x(this.t[k]), py = y(arr[k]);
        if (pen) ctx.lineTo(px, py); else ctx.moveTo(px, py);
        pen = true;
      }
      ctx.stroke();
    });
    let lx = left + 4;
    this.series.forEach((s) => {
      ctx.fillStyle = s.color; ctx.fillRect(lx, 2, 10, 8);
      ctx.fillStyle = "#1d2330"; ctx.fillText(s.name, lx + 13, 10);
      lx += 20 + ctx.measureText(s.name).width;
    });
  }
}

function formatTick(v) {
  const a = Math.abs(v);
  return a >= 100 ? v.toFixed(0) : a >= 10 ? v.toFixed(1) : v.toFixed(2);
}

window.StripChart = StripChart;
