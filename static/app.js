// The dashboard: jobs (polled), the launch form (from the OpenAPI schema), the selected job's
// series, experiment tables and the 3D viewer (an iframe on viser's own port, URL from /health).
"use strict";
const $ = (sel) => document.querySelector(sel);
// selected: the job whose series are drawn; pinned: chosen by a click (else the plots follow the
// running job, or the latest when none runs)
const state = { selected: null, pinned: false, charts: null, openapi: null, getValue: null, viewerUrl: null, seriesBusy: false };
window.dashboard = state; // for tests and the console

// "1 job", "2 jobs", "1,000+ steps" (a lower bound is plural)
function count(n, noun, { plural = `${noun}s`, atLeast = false } = {}) {
  return `${n.toLocaleString("en")}${atLeast ? "+" : ""} ${n === 1 && !atLeast ? noun : plural}`;
}

function fmt(v, digits = 3) { return v === null || v === undefined ? "" : typeof v === "number" ? Number(v.toPrecision(digits)).toString() : String(v); }

async function pollHealth() {
  try {
    state.health = await api.get("/health");
    state.healthError = null;
    const h = state.health;
    if (h.viewer && h.viewer !== state.viewerUrl) {
      state.viewerUrl = h.viewer;
      $("#viewer").src = h.viewer;
      $("#viewer-link").innerHTML = `<a href="${h.viewer}" target="_blank" rel="noopener">open in a tab</a>`;
    } else if (!h.viewer) {
      $("#viewer-link").textContent = "(no viewer on this server)";
    }
  } catch (e) { state.healthError = e.message; }  // a 503 names what fails
  showHealth();
}

// the server's line: device and version from /health (every 5 s), the queue and the running jobs
// from the jobs list (every second), so that they change when a job's row does
function showHealth() {
  const box = $("#health");
  if (state.healthError) { box.textContent = `server not healthy: ${state.healthError}`; return; }
  const h = state.health;
  if (!h) return;
  let queued = h.queue_length, running = h.running_job ?? "none";
  if (state.jobs) {
    queued = state.jobs.filter((j) => j.status === "queued").length;
    running = state.jobs.filter((j) => j.status === "running").map((j) => j.id).join(", ") || "none";
  }
  box.textContent = `${h.device} · queue ${queued} · running ${running} · v${h.version}`;
}

async function jobAction(id, what) {
  try {
    if (what === "cancel") await api.del(`/jobs/${id}`); else await api.post(`/jobs/${id}/${what}`);
  } catch (e) { alert(e.message); }
  pollJobs();
}

async function pollJobs() {
  let jobs;
  // the API lists the oldest first, 100 by default: ask for its most, so that new jobs show
  try { jobs = await api.get("/jobs?limit=1000"); } catch (e) { return; }
  state.jobs = jobs;
  const tbody = $("#jobs tbody");
  const old = new Map([...tbody.children].map((tr) => [tr.dataset.id, tr]));
  for (const j of jobs) {
    let tr = old.get(String(j.id));
    old.delete(String(j.id));
    if (!tr) { tr = newJobRow(j.id); tbody.append(tr); }
    showJobRow(tr, j);
    tr.classList.toggle("selected", j.id === state.selected);
  }
  old.forEach((tr) => tr.remove());
  showHealth();
  showLaunched();
  if (!state.pinned) {
    const running = jobs.find((j) => j.status === "running");
    const follow = running || jobs[jobs.length - 1];
    if (follow) selectJob(follow.id, false);
  }
}

// A row is made once per job and its cells are written only where their text changed: a poll never
// replaces the element under the pointer, so a click between two polls lands on what it aimed at.
function newJobRow(id) {
  const tr = document.createElement("tr");
  tr.dataset.id = id;
  tr.innerHTML = `<td></td><td></td><td class="status"></td>
    <td class="progress"><span class="bar"><span></span></span> <span class="pct"></span></td>
    <td></td><td></td><td class="actions"></td>`;
  return tr;
}

function setText(el, text) { if (el.textContent !== text) el.textContent = text; }
function setAttr(el, name, value) { if (el.getAttribute(name) !== value) el.setAttribute(name, value); }

function jobButtons(j) {
  const buttons = [];
  if (j.status === "running") buttons.push("pause");
  if (j.status === "paused" || j.status === "interrupted") buttons.push("resume");
  if (["queued", "running", "paused", "interrupted"].includes(j.status)) buttons.push("cancel");
  return buttons;
}

function showJobRow(tr, j) {
  const [id, scene, status, progress, step, ms, actions] = tr.cells;
  const pct = Math.round(100 * (j.progress || 0));
  setText(id, String(j.id));
  setText(scene, (j.spec && j.spec.scene && j.spec.scene.kind) || "");
  setText(status, j.status);
  setAttr(status, "class", `status status-${j.status}`);
  setAttr(status, "title", j.failure ? `${j.failure.reason} (step ${j.failure.step})` : "");
  setAttr(progress.querySelector(".bar > span"), "style", `width:${pct}%`);
  setText(progress.querySelector(".pct"), `${pct}%`);
  setText(step, `${j.step ?? ""}${j.total_steps ? " / " + j.total_steps : ""}`);
  setText(ms, fmt(msPerStep(j)));
  const buttons = jobButtons(j);
  if (actions.dataset.buttons !== buttons.join(" ")) {  // the buttons change with the job's state, not every poll
    actions.dataset.buttons = buttons.join(" ");
    actions.replaceChildren(...buttons.map((b) => {
      const button = document.createElement("button");
      button.type = "button";
      button.dataset.action = b;
      button.textContent = b;
      return button;
    }));
  }
}

// the launch's line follows what it queued: "job 7 running", then "job 7 done"
function showLaunched() {
  const l = state.launched, out = $("#launch-result");
  if (!l || !state.jobs) return;
  const byId = new Map(state.jobs.map((j) => [j.id, j]));
  if (l.kind === "job") {
    const j = byId.get(l.id);
    if (j) { setText(out, `job ${l.id} ${j.status}`); out.className = j.status === "failed" ? "error" : "ok"; }
    return;
  }
  const counts = {};
  for (const id of l.jobs) { const j = byId.get(id); if (j) counts[j.status] = (counts[j.status] || 0) + 1; }
  const parts = Object.entries(counts).map(([status, n]) => `${n} ${status}`).join(", ");
  setText(out, `experiment ${l.id} (${count(l.jobs.length, "job")})${parts ? ": " + parts : ""}`);
}

// the live EMA while a job runs; its summary's median once it has ended
function msPerStep(j) { return j.ms_per_step ?? (j.summary ? j.summary.ms_per_step_median : null); }

function selectJob(id, pinned) {
  state.pinned = pinned;
  $("#series-follow").hidden = !pinned;
  $("#series-job").textContent = `job ${id}${pinned ? "" : " (following the running or latest job)"}`;
  if (state.selected === id) return;
  state.selected = id;
  if (state.charts) state.charts.destroy();
  state.charts = new seriesPlots.JobCharts($("#plots"));
  document.querySelectorAll("#jobs tbody tr").forEach((tr) => tr.classList.toggle("selected", Number(tr.dataset.id) === id));
  pollSeries();
}

async function pollSeries() {
  if (state.selected === null || state.seriesBusy) return;
  state.seriesBusy = true;
  const id = state.selected, charts = state.charts;
  try {
    const rows = await api.get(`/jobs/${id}/series?format=json&from_step=${charts.lastStep + 1}`);
    if (state.selected === id) charts.add(rows);
  } catch (e) { /* a job without series yet */ }
  state.seriesBusy = false;
}

function launchPath() { return document.querySelector("input[name=mode]:checked").value === "experiment" ? "/experiments" : "/jobs"; }

// ------------------------------------------------------------------ launch: presets, estimate, confirm
const CONFIRM_SECONDS = 180; // a launch estimated longer than this asks first: one job blocks the queue
const JOB_ONLY = ["snapshot_interval", "checkpoint_interval", "final_snapshot"];

function presetValue() {
  const p = state.presets && state.presets.presets.find((x) => x.name === $("#launch-preset").value);
  if (!p) return {};
  $("#launch-preset-help").textContent = p.description;
  if (launchPath() === "/jobs") return p.request;
  const base = Object.fromEntries(Object.entries(p.request).filter(([k]) => !JOB_ONLY.includes(k)));
  return { base, snapshot_interval: p.request.snapshot_interval };
}

function buildLaunchForm() {
  state.getValue = schemaForm.buildForm(state.openapi, launchPath(), $("#launch-fields"), presetValue());
  updateEstimate();
}

function fmtSeconds(s) {
  if (s < 90) return `${Math.max(1, Math.round(s))} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}

function fmtBytes(b) { return b >= 2 ** 30 ? `${(b / 2 ** 30).toFixed(2)} GiB` : `${(b / 2 ** 20).toFixed(1)} MiB`; }

async function fetchEstimate() {
  return api.post(`${launchPath()}/estimate`, state.getValue());
}

function estimateText(e) {
  const jobs = e.jobs !== undefined ? `${count(e.jobs, "job")} · ` : "";
  return `${jobs}${count(e.fluid, "fluid particle")} · ${fmtBytes(e.bytes)} · ${count(e.steps, "step", { atLeast: !e.steps_exact })}` +
    ` · about ${fmtSeconds(e.seconds)} on ${e.device}`;
}

let estimateTimer = null;
function scheduleEstimate() { clearTimeout(estimateTimer); estimateTimer = setTimeout(updateEstimate, 300); }

async function updateEstimate() {
  const box = $("#launch-estimate");
  try {
    const e = await fetchEstimate();
    state.estimate = e;
    if (e.refused) { box.className = "error"; box.textContent = `would be refused: ${e.refused}`; return; }
    box.className = e.seconds > CONFIRM_SECONDS ? "warn" : "";
    box.textContent = estimateText(e);
    box.title = e.basis || "";
  } catch (err) { state.estimate = null; box.className = "error"; box.textContent = err.message; }
}

async function launch(ev) {
  ev.preventDefault();
  const path = launchPath();
  const out = $("#launch-result");
  try {
    let e = null;
    try { e = await fetchEstimate(); } catch (err) { /* invalid: the submit below says why */ }
    if (e && !e.refused && e.seconds > CONFIRM_SECONDS &&
        !window.confirm(`Estimated ${fmtSeconds(e.seconds)} on ${e.device} (${estimateText(e)}). ` +
                        "The queue runs one job at a time and a step cannot be interrupted. Queue it anyway?")) {
      state.launched = null;
      out.className = "error";
      out.textContent = "not queued";
      return;
    }
    const r = await api.post(path, state.getValue());
    out.className = "ok";
    if (path === "/experiments") {
      const jobs = r.jobs || r.job_ids || [];
      state.launched = { kind: "experiment", id: r.id, jobs };
      out.textContent = `experiment ${r.id} (${count(jobs.length, "job")}): ${jobs.length} queued`;
      rememberExperiment(r.id);
    } else {
      state.launched = { kind: "job", id: r.id };
      out.textContent = `job ${r.id} ${r.status}`;
    }
    pollJobs();
  } catch (e) { state.launched = null; out.className = "error"; out.textContent = e.message; }
}

function rememberExperiment(id) {
  const ids = JSON.parse(localStorage.getItem("experiments") || "[]");
  if (!ids.includes(id)) ids.push(id);
  localStorage.setItem("experiments", JSON.stringify(ids.slice(-10)));
  showExperiments();
}

// the plots of an experiment, drawn by the server; their URL changes when a job of it finishes
function experimentPlots(id, e) {
  const finished = e.rows.reduce((n, r) => n + (r.done || 0) + (r.failed || 0), 0);
  const kinds = ["cost_error"];
  if (e.rows.some((r) => Object.keys(r).some((k) => /^force_.*_y_mean$/.test(k)))) kinds.push("force");
  if (e.rows.some((r) => Object.keys(r).some((k) => /^body_.*_end_y$/.test(k)))) kinds.push("motion");
  return kinds.map((k) => `<img class="experiment-plot" data-kind="${k}" alt="experiment ${id}: ${k.replace("_", " ")} plot"
    src="/experiments/${id}/plot?kind=${k}&format=svg&v=${finished}">`).join("");
}

async function showExperiments() {
  const box = $("#experiments");
  const ids = JSON.parse(localStorage.getItem("experiments") || "[]");
  const parts = [];
  for (const id of ids.slice().reverse()) {
    try {
      const e = await api.get(`/experiments/${id}?format=json`);
      const cols = e.rows.length ? Object.keys(e.rows[0]) : [];
      // a long name may break after its underscores and dots (words, not mid-word)
      const head = cols.map((c) => `<th title="${c}">${c.replace(/[_.]/g, "$&<wbr>")}</th>`).join("");
      const body = e.rows.map((r) => `<tr>${cols.map((c) => `<td>${fmt(r[c], 4)}</td>`).join("")}</tr>`).join("");
      parts.push(`<h3>experiment ${id} ${e.done ? "(done)" : "(running)"}</h3>
        <div class="table-scroll"><table class="experiment" data-id="${id}"><thead><tr>${head}</tr></thead><tbody>${body}</tbody></table></div>
        <div class="experiment-plots" data-id="${id}">${experimentPlots(id, e)}</div>`);
    } catch (err) { parts.push(`<p class="error">experiment ${id}: ${err.message}</p>`); }
  }
  const html = parts.join("");
  if (html !== state.experimentsHtml) { state.experimentsHtml = html; box.innerHTML = html; } // unchanged: keep the images
}

async function main() {
  $("#jobs tbody").addEventListener("click", (ev) => {
    const tr = ev.target.closest("tr[data-id]");
    if (!tr) return;
    const action = ev.target.closest("button[data-action]");
    if (action) jobAction(Number(tr.dataset.id), action.dataset.action); else selectJob(Number(tr.dataset.id), true);
  });
  $("#series-follow").addEventListener("click", () => { state.pinned = false; $("#series-follow").hidden = true; pollJobs(); });
  $("#experiment-load").addEventListener("submit", (ev) => { ev.preventDefault(); rememberExperiment(Number($("#experiment-id").value)); });
  pollHealth(); pollJobs(); showExperiments();
  setInterval(pollJobs, 1000);
  setInterval(pollSeries, 1000);
  setInterval(pollHealth, 5000);
  setInterval(showExperiments, 5000);
  // the form needs the schema; the rest of the page works without it
  try { state.openapi = await api.get("/openapi.json"); } catch (e) {
    $("#launch-fields").innerHTML = `<p class="error">no API schema: ${e.message}</p>`;
    return;
  }
  try {
    state.presets = await api.get("/presets");
    for (const p of state.presets.presets) $("#launch-preset").append(new Option(p.name, p.name));
    $("#launch-preset").value = state.presets.default;
  } catch (e) { $("#launch-preset-help").textContent = `no presets: ${e.message}`; }
  buildLaunchForm();
  document.querySelectorAll("input[name=mode]").forEach((r) => r.addEventListener("change", buildLaunchForm));
  $("#launch-preset").addEventListener("change", buildLaunchForm);
  $("#launch-fields").addEventListener("input", scheduleEstimate);
  $("#launch-fields").addEventListener("change", scheduleEstimate);
  $("#launch").addEventListener("submit", launch);
}
main();
