// The dashboard: jobs (polled), the launch form (from the OpenAPI schema), the selected job's
// series, experiment tables and the 3D viewer (an iframe on viser's own port, URL from /health).
"use strict";
const $ = (sel) => document.querySelector(sel);
const state = { selected: null, charts: null, openapi: null, getValue: null, viewerUrl: null, seriesBusy: false };
window.dashboard = state; // for tests and the console

function fmt(v, digits = 3) { return v === null || v === undefined ? "" : typeof v === "number" ? Number(v.toPrecision(digits)).toString() : String(v); }

async function pollHealth() {
  try {
    const h = await api.get("/health");
    $("#health").textContent = `${h.device} · queue ${h.queue_length} · running ${h.running_job ?? "none"} · v${h.version}`;
    if (h.viewer && h.viewer !== state.viewerUrl) {
      state.viewerUrl = h.viewer;
      $("#viewer").src = h.viewer;
      $("#viewer-link").innerHTML = `<a href="${h.viewer}" target="_blank" rel="noopener">open in a tab</a>`;
    } else if (!h.viewer) {
      $("#viewer-link").textContent = "(no viewer on this server)";
    }
  } catch (e) { $("#health").textContent = `server not healthy: ${e.message}`; }  // a 503 names what fails
}

async function jobAction(id, what) {
  try {
    if (what === "cancel") await api.del(`/jobs/${id}`); else await api.post(`/jobs/${id}/${what}`);
  } catch (e) { alert(e.message); }
  pollJobs();
}

async function pollJobs() {
  let jobs;
  try { jobs = await api.get("/jobs"); } catch (e) { return; }
  const tbody = $("#jobs tbody");
  tbody.innerHTML = "";
  for (const j of jobs) {
    const tr = document.createElement("tr");
    tr.dataset.id = j.id;
    tr.className = j.id === state.selected ? "selected" : "";
    const pct = Math.round(100 * (j.progress || 0));
    const failure = j.failure ? ` title="${j.failure.reason} (step ${j.failure.step})"` : "";
    tr.innerHTML = `<td>${j.id}</td><td>${(j.spec && j.spec.scene && j.spec.scene.kind) || ""}</td>
      <td class="status status-${j.status}"${failure}>${j.status}</td>
      <td><span class="bar"><span style="width:${pct}%"></span></span> ${pct}%</td>
      <td>${j.step ?? ""}${j.total_steps ? " / " + j.total_steps : ""}</td><td>${fmt(j.ms_per_step)}</td><td class="actions"></td>`;
    const actions = tr.querySelector(".actions");
    const add = (label, what) => {
      const b = document.createElement("button");
      b.textContent = label;
      b.onclick = (ev) => { ev.stopPropagation(); jobAction(j.id, what); };
      actions.append(b);
    };
    if (j.status === "running") add("pause", "pause");
    if (j.status === "paused" || j.status === "interrupted") add("resume", "resume");
    if (["queued", "running", "paused", "interrupted"].includes(j.status)) add("cancel", "cancel");
    tr.onclick = () => selectJob(j.id);
    tbody.append(tr);
  }
  if (state.selected === null && jobs.length) selectJob(jobs[0].id);
}

function selectJob(id) {
  if (state.selected === id) return;
  state.selected = id;
  if (state.charts) state.charts.destroy();
  state.charts = new seriesPlots.JobCharts($("#plots"));
  $("#series-job").textContent = `job ${id}`;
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

function buildLaunchForm() {
  state.getValue = schemaForm.buildForm(state.openapi, launchPath(), $("#launch-fields"));
}

async function launch(ev) {
  ev.preventDefault();
  const path = launchPath();
  const out = $("#launch-result");
  try {
    const r = await api.post(path, state.getValue());
    out.className = "ok";
    if (path === "/experiments") {
      out.textContent = `experiment ${r.id} queued (${(r.jobs || r.job_ids || []).length} jobs)`;
      rememberExperiment(r.id);
    } else {
      out.textContent = `job ${r.id} ${r.status}`;
    }
    pollJobs();
  } catch (e) { out.className = "error"; out.textContent = e.message; }
}

function rememberExperiment(id) {
  const ids = JSON.parse(localStorage.getItem("experiments") || "[]");
  if (!ids.includes(id)) ids.push(id);
  localStorage.setItem("experiments", JSON.stringify(ids.slice(-10)));
  showExperiments();
}

async function showExperiments() {
  const box = $("#experiments");
  const ids = JSON.parse(localStorage.getItem("experiments") || "[]");
  const parts = [];
  for (const id of ids.slice().reverse()) {
    try {
      const e = await api.get(`/experiments/${id}?format=json`);
      const cols = e.rows.length ? Object.keys(e.rows[0]) : [];
      const head = cols.map((c) => `<th>${c}</th>`).join("");
      const body = e.rows.map((r) => `<tr>${cols.map((c) => `<td>${fmt(r[c], 4)}</td>`).join("")}</tr>`).join("");
      parts.push(`<h3>experiment ${id} ${e.done ? "(done)" : "(running)"}</h3>
        <table class="experiment" data-id="${id}"><thead><tr>${head}</tr></thead><tbody>${body}</tbody></table>`);
    } catch (err) { parts.push(`<p class="error">experiment ${id}: ${err.message}</p>`); }
  }
  box.innerHTML = parts.join("");
}

async function main() {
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
  buildLaunchForm();
  document.querySelectorAll("input[name=mode]").forEach((r) => r.addEventListener("change", buildLaunchForm));
  $("#launch").addEventListener("submit", launch);
}
main();
