// cfstream HMI: the page's logic. Everything the daemon sends (job names, reasons) is written
// with textContent, never as markup; the page has no inline script (the server's CSP forbids
// it). Events come from /api/events (Server-Sent Events); actions are POSTs carrying the
// session's CSRF token.
"use strict";

const $ = (id) => document.getElementById(id);
let csrf = null;
let loginEnabled = false;
let lastTick = null;
let ticks = [];  // arrival times (ms) of the last ticks, for the rate shown
const plots = new HmiPlots($("plot-velocity"), $("plot-position"), $("plot-sway"));

function text(id, value) { $(id).textContent = value === null || value === undefined ? "–" : String(value); }

function fixed(value, digits, unit) {
  return typeof value === "number" ? `${value.toFixed(digits)} ${unit}` : "–";
}

function message(msg, ok) {
  const el = $("message");
  el.textContent = msg;
  el.className = ok ? "message ok" : "message";
}

// -- events ---------------------------------------------------------------------------------

function onLink(link) {
  const el = $("link");
  el.className = link.connected ? "link up" : "link down";
  el.textContent = link.connected ? "daemon connected"
    : `daemon disconnected: ${link.error || "no answer"}; retrying every ${link.retry_s} s`;
  document.body.classList.toggle("stale", !link.connected);
  el.dataset.connected = String(link.connected);
}

function onTick(tick) {
  lastTick = tick;
  const state = $("state");
  state.textContent = tick.state || "unknown";
  state.className = `state ${tick.state || ""}`;
  state.dataset.state = tick.state || "";
  const held = $("held");
  held.hidden = !tick.held;
  held.textContent = tick.held ? `held: ${tick.held}` : "";
  const current = tick.current;
  if (current) {
    $("job").textContent = `${current.job} ${current.name}${current.stopping ? " (stopping)" : ""}`;
    $("progress").value = current.progress;
    text("progress-text", `${Math.round(100 * current.progress)} %  ${current.t.toFixed(1)} / ${
      typeof current.duration === "number" ? current.duration.toFixed(1) : "?"} s`);
  } else {
    $("job").textContent = "none";
    $("progress").value = 0;
    text("progress-text", null);
  }
  $("progress").dataset.progress = current ? String(current.progress) : "";
  plots.tick(tick);
  const now = performance.now();
  ticks.push(now);
  while (ticks.length && ticks[0] < now - 2000) ticks.shift();
  text("rate", `${(ticks.length / 2).toFixed(0)} updates/s`);
  buttons();
}

function onStatus(status) {
  const queue = $("queue");
  queue.replaceChildren(...(status.queue || []).map((q) => {
    const li = document.createElement("li");
    li.textContent = `${q.job} ${q.name}`;
    return li;
  }));
  $("queue-empty").hidden = (status.queue || []).length > 0;
  const body = $("results-body");
  body.replaceChildren(...(status.last_results || []).slice().reverse().map((r) => {
    const tr = document.createElement("tr");
    const cells = [r.job, r.name, r.event, fixed(r.duration, 2, "s"),
      fixed(r.residual_vibration, 4, "m"), r.reason || ""];
    cells.forEach((value, i) => {
      const td = document.createElement("td");
      td.textContent = value === null || value === undefined ? "–" : String(value);
      if (i === 2) td.className = String(r.event);
      tr.append(td);
    });
    return tr;
  }));
}

function onMove(move) {
  const r = move.result;
  text("move-job", `job ${move.job} ${r.job || ""}`);
  text("m-status", r.reason && r.reason !== r.status ? `${r.status}: ${r.reason}` : r.status);
  text("m-duration", `${fixed(r.duration, 2, "s")} (${fixed(r.planned_duration, 2, "s")})`);
  text("m-error", fixed(r.final_position_error, 4, "m"));
  text("m-max-sway", fixed(r.max_deflection, 4, "m"));
  text("m-residual", fixed(r.residual_vibration, 4, "m"));
  const t = r.timing || {};
  text("m-lateness", `${fixed(t.late_p50_us, 0, "µs")} / ${fixed(t.late_p99_us, 0, "µs")} / ${
    fixed(t.late_max_us, 0, "µs")}`);
  text("m-missed", `${t.missed ?? "–"} (${t.cycles ?? "–"})`);
  const link = $("download");
  link.href = `/api/cycle_log?job=${encodeURIComponent(move.job)}`;
  link.download = `cycles-${move.job}.csv`;
  link.hidden = false;
}

function connect() {
  const events = new EventSource("/api/events");
  const on = (kind, handle) => events.addEventListener(kind, (e) => handle(JSON.parse(e.data)));
  on("link", onLink);
  on("tick", onTick);
  on("status", onStatus);
  on("plan", (plan) => plots.setPlan(plan));
  on("move", onMove);
  events.onerror = () => onLink({ connected: false, error: "the HMI server does not answer",
    retry_s: 3 });
}

function frame() {
  if (!document.hidden) plots.draw();
  setTimeout(() => requestAnimationFrame(frame), 50);  // at most 20 redraws a second
}

// -- actions --------------------------------------------------------------------------------

function buttons() {
  const operator = csrf !== null;
  const state = lastTick ? lastTick.state : null;
  const connected = $("link").dataset.connected === "true";
  $("stop").disabled = !operator || !connected;
  $("cancel").disabled = !operator || !connected || state !== "running";
  $("resume").disabled = !operator || !connected || state !== "held";
  $("job-file").disabled = !operator || !connected;
  $("submit").disabled = !operator || !connected || !$("job-file").files.length;
  for (const id of ["stop", "cancel", "resume", "submit"]) {
    $(id).title = operator ? "" : "log in to operate";
  }
}

function confirmAction(question) {
  const dialog = $("confirm");
  $("confirm-text").textContent = question;
  return new Promise((resolve) => {
    const done = (answer) => () => { dialog.close(); resolve(answer); };
    $("confirm-yes").onclick = done(true);
    $("confirm-no").onclick = done(false);
    dialog.oncancel = done(false);
    dialog.showModal();
  });
}

async function post(path, body, type) {
  const headers = { "X-CSRF-Token": csrf || "" };
  if (body !== undefined) headers["Content-Type"] = type || "application/json";
  const response = await fetch(path, {
    method: "POST", headers, credentials: "same-origin",
    body: body === undefined ? undefined : (type ? body : JSON.stringify(body)),
  });
  let reply;
  try { reply = await response.json(); } catch { reply = { ok: false, error: response.statusText }; }
  if (response.status === 401 && path !== "/api/login") { csrf = null; showLogin(); }
  return reply;
}

async function act(what, path, body, type) {
  message(`${what}…`, true);
  const reply = await post(path, body, type);
  if (!reply.ok) {
    message(`${what} refused: ${reply.error}${reply.key ? ` (${reply.key})` : ""}`, false);
    return null;
  }
  return reply;
}

async function stop() {
  const reply = await act("stop", "/api/stop", {});
  if (reply) message(reply.stopping ? `job ${reply.stopping}: controlled stop under way; queue held`
    : "queue held; resume releases it", true);
}

async function cancel() {
  const job = lastTick && lastTick.current ? lastTick.current.job : null;
  const reply = await act("cancel", "/api/cancel", { job });
  if (reply) message(`job ${reply.job} ${reply.name}: ${reply.action === "stopping"
    ? "controlled stop under way" : "dropped from the queue"}`, true);
}

async function resume() {
  const queued = $("queue").children.length;
  if (!await confirmAction(`Release the held queue? ${queued} queued job(s) will move the crane.`)) return;
  const reply = await act("resume", "/api/resume", {});
  if (reply) message("queue released", true);
}

async function submit() {
  const file = $("job-file").files[0];
  if (!file) return;
  if (!await confirmAction(`Submit ${file.name}? The crane moves when it reaches the front of the queue.`)) return;
  const data = await file.arrayBuffer();
  const reply = await act(`submit ${file.name}`, `/api/submit?name=${encodeURIComponent(file.name)}`,
    data, "application/octet-stream");
  if (reply) {
    message(`job ${reply.job} ${reply.name} accepted, number ${reply.position} in the queue${
      reply.held ? ` (the queue is held: ${reply.held})` : ""}`, true);
  }
}

// -- login ----------------------------------------------------------------------------------

function showLogin() {
  $("login").hidden = !loginEnabled || csrf !== null;
  $("operator").hidden = csrf === null;
  $("readonly").hidden = loginEnabled;
  buttons();
}

async function session() {
  const reply = await (await fetch("/api/session", { credentials: "same-origin" })).json();
  loginEnabled = reply.login_enabled;
  csrf = reply.csrf;
  showLogin();
}

async function login(event) {
  event.preventDefault();
  const reply = await act("log in", "/api/login", { password: $("password").value });
  $("password").value = "";
  if (reply) { csrf = reply.csrf; message("logged in", true); }
  showLogin();
}

async function logout() {
  await post("/api/logout", {});
  csrf = null;
  message("logged out", true);
  showLogin();
}

document.addEventListener("DOMContentLoaded", () => {
  $("login").addEventListener("submit", login);
  $("logout").addEventListener("click", logout);
  $("stop").addEventListener("click", stop);
  $("cancel").addEventListener("click", cancel);
  $("resume").addEventListener("click", resume);
  $("submit").addEventListener("click", submit);
  $("job-file").addEventListener("change", buttons);
  session().catch((e) => message(`cannot reach the HMI server: ${e}`, false));
  connect();
  frame();
});
