// cfstream HMI: the live plots (uPlot, vendored in static/, MIT). Each chart holds the last
// WINDOW_S of samples per axis and, when a move runs, its planned command drawn over them
// (up to AHEAD_S into the future). Global: HmiPlots (no modules: the page loads plain files).
"use strict";

const WINDOW_S = 60;
const AHEAD_S = 10;
// colour by what a curve is (actual, setpoint, plan), dash by axis (up to four told apart)
const COLORS = { actual: "#1565c0", command: "#ef6c00", plan: "#616161" };
const DASHES = [[], [8, 3], [3, 3], [12, 3, 3, 3]];

class LiveChart {
  // element: the chart's container; unit: the y axis' label; series: [{label, axis, kind,
  // key, plan}], key naming the sample's field, plan the planned curve's ("velocity",
  // "position") or none, kind its colour.
  constructor(element, title, unit, series) {
    this.element = element;
    this.series = series;
    this.live = [];     // [t, ...one value per live series]
    const opts = {
      title, width: this.width(), height: 200,
      scales: { x: { time: true, range: () => this.range() } },
      axes: [{}, { label: unit }],
      series: [{}, ...series.map((s, i) => ({
        label: s.label, stroke: COLORS[s.kind], width: s.kind === "actual" ? 2 : 1.5,
        dash: DASHES[s.axis % DASHES.length], spanGaps: true, points: { show: false },
      }))],
      legend: { live: false },
    };
    this.chart = new uPlot(opts, [[], ...series.map(() => [])], element);
    this.plan = null;   // [t[], ...y[] per series (null where the series is not planned)]
    this.now = 0;
  }

  width() { return Math.max(280, this.element.clientWidth || 600); }

  range() { return [this.now - WINDOW_S, this.now + AHEAD_S]; }

  push(t, values) {
    this.now = t;
    this.live.push([t, ...values]);
    const oldest = t - WINDOW_S;
    let drop = 0;
    while (drop < this.live.length && this.live[drop][0] < oldest) drop++;
    if (drop) this.live.splice(0, drop);
  }

  setPlan(plan) { this.plan = plan; }

  draw() {
    const n = this.series.length;
    const rows = this.live.map((row) => ({ t: row[0], live: row.slice(1), plan: null }));
    if (this.plan) {
      const [times, ...curves] = this.plan;
      for (let i = 0; i < times.length; i++) {
        if (times[i] < this.now - WINDOW_S || times[i] > this.now + AHEAD_S) continue;
        rows.push({ t: times[i], live: null, plan: curves.map((c) => (c ? c[i] : null)) });
      }
      rows.sort((a, b) => a.t - b.t);
    }
    const data = [rows.map((r) => r.t)];
    for (let s = 0; s < n; s++) {
      const planned = this.series[s].plan;
      data.push(rows.map((r) => (planned ? (r.plan ? r.plan[s] : null)
        : (r.live ? r.live[s] : null))));
    }
    this.chart.setData(data);
    this.element.dataset.points = String(this.live.length);
    this.element.dataset.planned = String(this.plan ? this.plan[0].length : 0);
  }

  resize() { this.chart.setSize({ width: this.width(), height: 200 }); }
}

class HmiPlots {
  constructor(velocity, position, sway) {
    this.elements = { velocity, position, sway };
    this.axes = null;
    this.charts = null;
    this.planJob = null;
    this.planStart = null;
    window.addEventListener("resize", () => this.charts && this.charts.forEach((c) => c.resize()));
  }

  // The charts are made once the axes are known (the first tick names them).
  build(axes) {
    this.axes = axes;
    const velocity = [], position = [], sway = [];
    axes.forEach((name, a) => {
      // the plan first: what happens is drawn over it
      velocity.push({ label: `${name} plan`, axis: a, kind: "plan", plan: "velocity" },
        { label: `${name} actual`, axis: a, kind: "actual", key: "velocity" },
        { label: `${name} setpoint`, axis: a, kind: "command", key: "command" });
      position.push({ label: `${name} plan`, axis: a, kind: "plan", plan: "position" },
        { label: `${name} actual`, axis: a, kind: "actual", key: "position" });
      sway.push({ label: `${name} sway`, axis: a, kind: "actual", key: "sway" });
    });
    this.charts = [
      new LiveChart(this.elements.velocity, "velocity", "m/s", velocity),
      new LiveChart(this.elements.position, "position", "m", position),
      new LiveChart(this.elements.sway, "sway (deflection)", "m", sway),
    ];
  }

  tick(tick) {
    const names = Object.keys(tick.axes);
    if (!this.charts || names.join() !== this.axes.join()) this.build(names);
    const current = tick.current;
    if (current && current.job === this.planJob) {
      const start = tick.t - current.t;  // delays only make it later: keep the earliest
      if (this.planStart === null || start < this.planStart) {
        this.planStart = start;
        this.applyPlan();
      }
    }
    for (const chart of this.charts) {
      chart.push(tick.t, chart.series.map((s) => {
        if (s.plan) return null;
        // between moves the daemon reports the last residual sway (an amplitude) as the
        // sway: not a deflection, so not drawn as one (it is among the move's figures)
        if (s.key === "sway" && !current) return null;
        const value = tick.axes[this.axes[s.axis]][s.key];
        return typeof value === "number" ? value : null;
      }));
    }
  }

  // plan: the daemon's plan reply (velocity setpoints per axis every stride ticks).
  setPlan(plan) {
    if (plan.job !== this.planJob) this.planStart = null;  // a new job: its start to find
    this.plan = plan;
    this.planJob = plan.job;
    this.applyPlan();
  }

  applyPlan() {
    const plan = this.plan;
    if (!plan || !this.charts || this.planStart === null) return;
    const step = plan.period * plan.stride;
    const curves = {};
    let length = 0;
    for (const [name, axis] of Object.entries(plan.axes)) {
      const v = axis.velocity;
      const p = new Array(v.length);
      let x = axis.start;
      for (let i = 0; i < v.length; i++) { p[i] = x; x += v[i] * step; }
      curves[name] = { velocity: v, position: p };
      length = Math.max(length, v.length);
    }
    const first = this.planStart + (plan.start_t || 0);  // a later step starts after 0
    const times = Array.from({ length }, (_, i) => first + i * step);
    for (const chart of this.charts) {
      chart.setPlan([times, ...chart.series.map((s) => {
        const curve = s.plan && curves[this.axes[s.axis]];
        return curve ? curve[s.plan] : null;
      })]);
    }
  }

  draw() { if (this.charts) this.charts.forEach((c) => c.draw()); }
}

window.HmiPlots = HmiPlots;
