// Line plots on canvas: series of [t, value] points, an optional dashed cap line.
"use strict";
const PLOT_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"];

function drawPlot(canvas, series, opts) {
  const ctx = canvas.getContext("2d"), W = canvas.width, H = canvas.height, L = 36, B = 16;
  ctx.clearRect(0, 0, W, H);
  let t0 = Infinity, t1 = -Infinity, vmax = opts && opts.cap ? opts.cap * 1.1 : 1e-9;
  for (const s of series) for (const [t, v] of s.points) {
    if (t < t0) t0 = t; if (t > t1) t1 = t; if (v > vmax) vmax = v;
  }
  if (!isFinite(t0)) { t0 = 0; t1 = 1; }
  if (opts && opts.t0 !== undefined) t0 = Math.min(t0, opts.t0);
  if (t1 - t0 < 1) t1 = t0 + 1;
  const X = t => L + (W - L - 4) * (t - t0) / (t1 - t0), Y = v => H - B - (H - B - 6) * v / vmax;
  ctx.strokeStyle = "#ccc"; ctx.fillStyle = "#667"; ctx.font = "10px sans-serif"; ctx.lineWidth = 1;
  ctx.beginPath(); ctx.moveTo(L, 4); ctx.lineTo(L, H - B); ctx.lineTo(W - 2, H - B); ctx.stroke();
  ctx.fillText(vmax.toFixed(0), 2, 12); ctx.fillText("0", 2, H - B);
  ctx.fillText(t0.toFixed(1) + " s", L, H - 3); ctx.fillText(t1.toFixed(1) + " s", W - 44, H - 3);
  if (opts && opts.cap) {
    ctx.setLineDash([5, 4]); ctx.strokeStyle = "#d33";
    ctx.beginPath(); ctx.moveTo(L, Y(opts.cap)); ctx.lineTo(W - 2, Y(opts.cap)); ctx.stroke(); ctx.setLineDash([]);
  }
  series.forEach((s, i) => {
    ctx.strokeStyle = s.colour || PLOT_COLOURS[i % PLOT_COLOURS.length]; ctx.beginPath();
    s.points.forEach(([t, v], j) => (j ? ctx.lineTo(X(t), Y(v)) : ctx.moveTo(X(t), Y(v))));
    ctx.stroke();
  });
}
