// tdcontrol report: figures that enlarge and interactive time-series charts, no dependencies.
// Each <canvas data-chart="ID"> draws the JSON in <script id="ID" type="application/json">:
// {"title", "unit", "series": {name: {"t": [...], "y": [...]}}} plus "colors" {name: css}.
// Wheel: zoom the time axis about the cursor; drag: pan; double-click: whole run; hover: values.
(function () {
  "use strict";
  function niceStep(span, count) {
    var raw = span / Math.max(1, count), mag = Math.pow(10, Math.floor(Math.log10(raw)));
    var f = raw / mag;
    return (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * mag;
  }
  function fmt(x, step) {
    // One format per axis: as many decimals as the tick step needs, never exponents mixed in.
    var d = Math.max(0, Math.min(6, -Math.floor(Math.log10(step) + 1e-9)));
    return x.toFixed(d);
  }
  function lowerBound(a, x) {
    var lo = 0, hi = a.length;
    while (lo < hi) { var m = (lo + hi) >> 1; if (a[m] < x) lo = m + 1; else hi = m; }
    return lo;
  }
  function Chart(canvas, spec) {
    this.c = canvas; this.spec = spec; this.names = Object.keys(spec.series);
    var t0 = Infinity, t1 = -Infinity;
    this.names.forEach(function (n) {
      var t = spec.series[n].t; if (t.length) { t0 = Math.min(t0, t[0]); t1 = Math.max(t1, t[t.length - 1]); }
    });
    this.full = [t0, t1]; this.view = [t0, t1]; this.hover = null;
    this.pad = {l: 62, r: 12, t: 22, b: 26};
    this.bind(); this.draw();
  }
  Chart.prototype.px = function (t) {
    var w = this.c.width - this.pad.l - this.pad.r;
    return this.pad.l + (t - this.view[0]) / (this.view[1] - this.view[0]) * w;
  };
  Chart.prototype.time = function (x) {
    var w = this.c.width - this.pad.l - this.pad.r;
    return this.view[0] + (x - this.pad.l) / w * (this.view[1] - this.view[0]);
  };
  Chart.prototype.yRange = function () {
    var lo = Infinity, hi = -Infinity, self = this;
    this.names.forEach(function (n) {
      var s = self.spec.series[n], i = Math.max(0, lowerBound(s.t, self.view[0]) - 1);
      var j = Math.min(s.t.length, lowerBound(s.t, self.view[1]) + 1);
      for (var k = i; k < j; k++) { var v = s.y[k]; if (v !== null) { if (v < lo) lo = v; if (v > hi) hi = v; } }
    });
    if (!(hi > lo)) { lo -= 1; hi += 1; }
    var m = 0.05 * (hi - lo); return [lo - m, hi + m];
  };
  Chart.prototype.draw = function () {
    var c = this.c, g = c.getContext("2d"), p = this.pad, self = this;
    var W = c.width, H = c.height, yr = this.yRange();
    var py = function (v) { return p.t + (yr[1] - v) / (yr[1] - yr[0]) * (H - p.t - p.b); };
    g.clearRect(0, 0, W, H); g.font = "11px system-ui, sans-serif"; g.fillStyle = "#222";
    g.fillText(this.spec.title + " [" + this.spec.unit + "]", p.l, 14);
    g.strokeStyle = "#e3e3e3"; g.lineWidth = 1;
    var ys = niceStep(yr[1] - yr[0], 5), ts = niceStep(this.view[1] - this.view[0], 8);
    g.textAlign = "right";
    for (var v = Math.ceil(yr[0] / ys) * ys; v <= yr[1]; v += ys) {
      g.beginPath(); g.moveTo(p.l, py(v)); g.lineTo(W - p.r, py(v)); g.stroke();
      g.fillText(fmt(v, ys), p.l - 4, py(v) + 4);
    }
    g.textAlign = "center";
    for (var t = Math.ceil(this.view[0] / ts) * ts; t <= this.view[1]; t += ts) {
      g.beginPath(); g.moveTo(this.px(t), p.t); g.lineTo(this.px(t), H - p.b); g.stroke();
      g.fillText(fmt(t, ts), this.px(t), H - p.b + 14);
    }
    g.fillText("t [s]", W - p.r - 12, H - 2);
    g.save(); g.beginPath(); g.rect(p.l, p.t, W - p.l - p.r, H - p.t - p.b); g.clip();
    // Thin, slightly transparent lines: where controllers overlap every one stays visible.
    g.globalAlpha = 0.8; g.lineWidth = 1.1;
    this.names.slice().reverse().forEach(function (n) {
      var s = self.spec.series[n], i = Math.max(0, lowerBound(s.t, self.view[0]) - 1);
      var j = Math.min(s.t.length, lowerBound(s.t, self.view[1]) + 1), open = false;
      g.strokeStyle = self.spec.colors[n] || "#555"; g.beginPath();
      for (var k = i; k < j; k++) {
        if (s.y[k] === null) { open = false; continue; }
        var x = self.px(s.t[k]), y = py(s.y[k]);
        if (open) g.lineTo(x, y); else { g.moveTo(x, y); open = true; }
      }
      g.stroke();
    });
    g.restore(); g.globalAlpha = 1;
    g.strokeStyle = "#999"; g.strokeRect(p.l, p.t, W - p.l - p.r, H - p.t - p.b);
    if (this.hover !== null) {
      var th = this.time(this.hover), lines = ["t = " + th.toFixed(3) + " s"];
      g.strokeStyle = "#444"; g.beginPath(); g.moveTo(this.hover, p.t); g.lineTo(this.hover, H - p.b); g.stroke();
      this.names.forEach(function (n) {
        var s = self.spec.series[n], k = Math.min(s.t.length - 1, lowerBound(s.t, th));
        if (k >= 0 && s.y[k] !== null) lines.push(n + ": " + s.y[k].toPrecision(4) + " " + self.spec.unit);
      });
      var bw = 8 + Math.max.apply(null, lines.map(function (l) { return g.measureText(l).width; }));
      var bx = this.hover + 10 + bw > W - p.r ? this.hover - 10 - bw : this.hover + 10;
      g.fillStyle = "rgba(255,255,255,0.92)"; g.fillRect(bx, p.t + 4, bw, 14 * lines.length + 6);
      g.textAlign = "left";
      lines.forEach(function (l, i) {
        g.fillStyle = i === 0 ? "#222" : (self.spec.colors[self.names[i - 1]] || "#222");
        g.fillText(l, bx + 4, p.t + 18 + 14 * i);
      });
    }
    c.dataset.drawn = String(Number(c.dataset.drawn || 0) + 1);
  };
  Chart.prototype.bind = function () {
    var self = this, c = this.c, drag = null;
    function x(e) { var r = c.getBoundingClientRect(); return (e.clientX - r.left) * c.width / r.width; }
    c.addEventListener("wheel", function (e) {
      e.preventDefault();
      var t = self.time(x(e)), f = e.deltaY < 0 ? 0.8 : 1.25;
      var a = t - (t - self.view[0]) * f, b = t + (self.view[1] - t) * f;
      self.view = [Math.max(self.full[0], a), Math.min(self.full[1], b)]; self.draw();
    }, {passive: false});
    c.addEventListener("mousedown", function (e) { drag = {x: x(e), view: self.view.slice()}; });
    window.addEventListener("mouseup", function () { drag = null; });
    c.addEventListener("mousemove", function (e) {
      if (drag) {
        var w = c.width - self.pad.l - self.pad.r, dt = (x(e) - drag.x) / w * (drag.view[1] - drag.view[0]);
        var a = drag.view[0] - dt, b = drag.view[1] - dt;
        if (a < self.full[0]) { b += self.full[0] - a; a = self.full[0]; }
        if (b > self.full[1]) { a -= b - self.full[1]; b = self.full[1]; }
        self.view = [a, b];
      }
      self.hover = x(e); self.draw();
    });
    c.addEventListener("mouseleave", function () { self.hover = null; self.draw(); });
    c.addEventListener("dblclick", function () { self.view = self.full.slice(); self.draw(); });
  };
  function zoomable() {
    document.querySelectorAll("figure img").forEach(function (img) {
      img.addEventListener("click", function () {
        var o = document.createElement("div"); o.className = "overlay";
        var big = document.createElement("img"); big.src = img.src; big.alt = img.alt;
        o.appendChild(big); o.addEventListener("click", function () { o.remove(); });
        document.body.appendChild(o);
      });
    });
  }
  window.addEventListener("error", function (e) { document.body.dataset.jsError = String(e.message); });
  document.addEventListener("DOMContentLoaded", function () {
    zoomable();
    var n = 0;
    document.querySelectorAll("canvas[data-chart]").forEach(function (c) {
      new Chart(c, JSON.parse(document.getElementById(c.dataset.chart).textContent)); n++;
    });
    document.body.dataset.chartsDrawn = String(n);
    var marker = document.createElement("div"); marker.id = "tdc-charts-drawn";
    marker.textContent = "charts drawn: " + n; marker.hidden = true; document.body.appendChild(marker);
  });
})();
