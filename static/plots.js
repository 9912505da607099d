// The series of one job as uPlot charts, fed incrementally (rows since the last poll).
"use strict";
const seriesPlots = (() => {
  const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"];
  const MAX_POINTS = 5000; // keep the charts light: older rows are thinned when this is exceeded
  // each chart: a title and the columns it draws (those present in the job's rows)
  function chartDefs(columns) {
    const forces = columns.filter((c) => /^force_.*_y$/.test(c));
    const sideways = columns.filter((c) => /^force_.*_[xz]$/.test(c));
    const torques = columns.filter((c) => /^torque_.*_[xyz]$/.test(c));
    // moving solids: body_<name>_<x|y|z> (position), _v<xyz> (velocity), _q<wxyz> (orientation), _w<xyz> (angular velocity)
    const positions = columns.filter((c) => /^body_.*_[xyz]$/.test(c));
    const velocities = columns.filter((c) => /^body_.*_v[xyz]$/.test(c));
    const orientations = columns.filter((c) => /^body_.*_q[wxyz]$/.test(c));
    const spins = columns.filter((c) => /^body_.*_w[xyz]$/.test(c));
    const defs = [
      { title: "ms per step", cols: ["ms_total", "wall_ms"] },
      { title: "solver iterations per step", cols: ["density_iterations", "divergence_iterations"] },
      { title: "density error (fraction of ρ0)", cols: ["density_error", "divergence_error"], exp: true },
    ];
    if (forces.length) defs.push({ title: "force F_y [N]", cols: forces });
    if (sideways.length) defs.push({ title: "force F_x, F_z [N]", cols: sideways });
    if (torques.length) defs.push({ title: "torque about each solid's centre [N·m]", cols: torques });
    if (positions.length) defs.push({ title: "moving solids: position [m]", cols: positions });
    if (velocities.length) defs.push({ title: "moving solids: velocity [m/s]", cols: velocities });
    if (orientations.length) defs.push({ title: "moving solids: orientation (quaternion)", cols: orientations });
    if (spins.length) defs.push({ title: "moving solids: angular velocity [rad/s]", cols: spins });
    defs.push({ title: "fluid put back per step (past walls, inside solids) and lost", cols: ["past_walls", "inside_solids", "lost"] });
    defs.push({ title: "deepest put-back beyond a surface [m]", cols: ["penetration"] });
    return defs.map((d) => ({ ...d, cols: d.cols.filter((c) => columns.includes(c)) })).filter((d) => d.cols.length);
  }
  class JobCharts {
    constructor(container) {
      this.container = container;
      this.rows = [];
      this.charts = null;
    }
    get lastStep() { return this.rows.length ? this.rows[this.rows.length - 1].step : 0; }
    add(rows) {
      if (!rows.length) return;
      this.rows.push(...rows);
      if (this.rows.length > MAX_POINTS) this.rows = this.rows.filter((_, k) => k % 2 === 0 || k > this.rows.length - MAX_POINTS / 2);
      if (!this.charts) this.create(Object.keys(this.rows[0]));
      this.redraw();
    }
    create(columns) {
      this.container.innerHTML = "";
      const width = Math.max(300, this.container.clientWidth - 10);
      this.charts = chartDefs(columns).map((d) => {
        const div = document.createElement("div");
        div.className = "plot";
        div.dataset.title = d.title;
        this.container.append(div);
        const opts = {
          title: d.title, width, height: 170, scales: { x: { time: false } },
          // small fractions (1e-4) need exponent ticks: uPlot's default ticks would all read "0"
          axes: [{}, d.exp ? { size: 60, values: (u, ticks) => ticks.map((v) => v.toExponential(1)) } : {}],
          series: [{ label: "step" }, ...d.cols.map((c, k) => ({ label: c, stroke: COLORS[k % COLORS.length], width: 1.5 }))],
        };
        return { def: d, plot: new uPlot(opts, [[], ...d.cols.map(() => [])], div) };
      });
    }
    redraw() {
      const x = this.rows.map((r) => r.step);
      for (const c of this.charts) c.plot.setData([x, ...c.def.cols.map((col) => this.rows.map((r) => r[col]))]);
    }
    destroy() { if (this.charts) this.charts.forEach((c) => c.plot.destroy()); this.container.innerHTML = ""; }
  }
  return { JobCharts };
})();
