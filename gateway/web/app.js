// The Dyad clinic page: participants, running a session with live progress, reports.
// Plain JavaScript, no framework and nothing fetched but this gateway's own API. The access
// token lives in sessionStorage (gone when the tab closes) and goes out as
// `authorization: Bearer <token>` on every call; since a browser cannot put that header on a
// navigation or an EventSource, progress is read with fetch() as a stream of server-sent
// events and reports are fetched and shown in a sandboxed frame.
"use strict";

const TOKEN_KEY = "dyad.token";
const $ = (id) => document.getElementById(id);

function token() {
  return sessionStorage.getItem(TOKEN_KEY) || "";
}

function headers(extra) {
  const h = Object.assign({}, extra || {});
  const t = token();
  if (t) h["authorization"] = "Bearer " + t;
  return h;
}

function say(text, isError) {
  const s = $("status");
  s.textContent = text;
  s.className = isError ? "error" : "";
}

// One API call; a refusal throws an Error with the server's message and HTTP status.
async function api(method, path, body) {
  const init = { method, headers: headers(body === undefined ? {} : { "content-type": "application/json" }) };
  if (body !== undefined) init.body = JSON.stringify(body);
  const r = await fetch(path, init);
  const text = await r.text();
  let v = null;
  try { v = text ? JSON.parse(text) : null; } catch (_) { v = text; }
  if (!r.ok) {
    const msg = v && v.error ? v.error.code + ": " + v.error.message : "HTTP " + r.status;
    const e = new Error(msg);
    e.status = r.status;
    throw e;
  }
  return v;
}

function cell(tr, text) {
  const td = document.createElement("td");
  td.textContent = text === undefined || text === null ? "" : String(text);
  tr.appendChild(td);
  return td;
}

function button(td, label, onClick) {
  const b = document.createElement("button");
  b.type = "button";
  b.textContent = label;
  b.addEventListener("click", onClick);
  td.appendChild(b);
  return b;
}

async function loadProtocols() {
  const v = await api("GET", "/api/v1/protocols");
  const sel = $("protocol");
  sel.textContent = "";
  for (const p of v.protocols) {
    const o = document.createElement("option");
    o.value = p.name;
    o.textContent = p.name + " (" + p.trials_per_visit.join(" + ") + " trials)";
    sel.appendChild(o);
  }
  const demo = document.createElement("option");
  demo.value = "";
  demo.textContent = "demo block (ball-in-bowl at the 4 resonances)";
  sel.appendChild(demo);
}

async function loadParticipants() {
  const v = await api("GET", "/api/v1/participants");
  const body = $("participants").querySelector("tbody");
  body.textContent = "";
  for (const p of v.participants) {
    const tr = document.createElement("tr");
    cell(tr, p.code);
    cell(tr, p.participant_id);
    cell(tr, p.group);
    cell(tr, p.sessions.length);
    const td = cell(tr, "");
    button(td, "Report", () => showReport("/api/v1/participants/" + encodeURIComponent(p.participant_id) + "/report", "participant " + (p.code || p.participant_id)));
    button(td, "Run", () => { $("start-participant").value = p.participant_id; $("start-participant").focus(); });
    body.appendChild(tr);
  }
}

async function loadSessions() {
  const v = await api("GET", "/api/v1/sessions");
  const body = $("sessions").querySelector("tbody");
  body.textContent = "";
  for (const s of v.sessions) {
    const tr = document.createElement("tr");
    tr.dataset.session = s.session_id;
    cell(tr, s.session_id);
    cell(tr, (s.code || "") + " (" + s.participant_id + ")");
    cell(tr, s.protocol);
    cell(tr, s.status);
    cell(tr, s.created_at);
    const td = cell(tr, "");
    button(td, "Report", () => showReport(sessionPath(s.session_id) + "/report", "session " + s.session_id));
    button(td, "Watch", () => watch(s.session_id));
    body.appendChild(tr);
  }
}

async function refresh() {
  try {
    await Promise.all([loadProtocols(), loadParticipants(), loadSessions()]);
    say(token() ? "Signed in with a token." : "No token: paste one above (calls will be refused).");
  } catch (e) {
    say(e.message, true);
  }
}

function sessionPath(id) {
  return "/api/v1/sessions/" + encodeURIComponent(id);
}

// ---- the live session ----

let watching = null; // { id, controller }

function showSummary(s) {
  $("live").hidden = false;
  $("live-id").textContent = s.session_id;
  const st = $("live-state");
  st.textContent = s.state || s.status;
  st.className = "state-" + (s.state || s.status);
  setProgress(s.stored, s.planned);
  $("live-reason").textContent = s.reason || "";
}

function setProgress(done, total) {
  const p = $("live-progress");
  p.max = Math.max(total || 0, 1);
  p.value = done || 0;
  $("live-count").textContent = (done || 0) + " / " + (total || 0) + " trials";
}

function logLine(text) {
  const li = document.createElement("li");
  li.textContent = text;
  const log = $("live-log");
  log.insertBefore(li, log.firstChild);
  while (log.childNodes.length > 200) log.removeChild(log.lastChild);
}

function describe(ev) {
  switch (ev.kind) {
    case "trial_stored": {
      const t = ev.trial;
      const what = t.task + (t.no_resonance ? "" : " " + t.resonance_hz + " Hz") + ", " + t.arm_role + " " + t.side;
      const e = t.no_resonance ? "" : ", E@R " + Number(t.energy_at_resonance).toFixed(3);
      return "trial " + t.ordinal + " stored: " + what + e + (t.excluded ? " (excluded: " + t.exclusion_reason + ")" : "");
    }
    case "step_done":
      return (ev.step ? ev.step.kind : "step") + " done";
    case "state_changed":
      return "state " + ev.state + (ev.reason ? ": " + ev.reason : "");
    case "summary":
      return "session " + ev.summary.state + ": " + ev.summary.stored + " of " + ev.summary.planned + " trials stored";
    default:
      return ev.kind;
  }
}

function onEvent(ev) {
  setProgress(ev.done, ev.total);
  if (ev.kind === "state_changed") {
    $("live-state").textContent = ev.state;
    $("live-state").className = "state-" + ev.state;
    $("live-reason").textContent = ev.reason || "";
  }
  if (ev.kind === "summary") showSummary(ev.summary);
  logLine(describe(ev));
}

// Reads the session's server-sent events with fetch (so the token can go in a header).
async function watch(id) {
  if (watching) watching.controller.abort();
  const controller = new AbortController();
  watching = { id, controller };
  $("live-log").textContent = "";
  try {
    showSummary(await api("GET", sessionPath(id)));
    const r = await fetch(sessionPath(id) + "/events", { headers: headers({ accept: "text/event-stream" }), signal: controller.signal });
    if (!r.ok) {
      const v = await r.json().catch(() => null);
      throw new Error(v && v.error ? v.error.code + ": " + v.error.message : "HTTP " + r.status);
    }
    const reader = r.body.getReader();
    const decoder = new TextDecoder();
    let buf = "";
    for (;;) {
      const { value, done } = await reader.read();
      if (done) break;
      buf += decoder.decode(value, { stream: true });
      let cut;
      while ((cut = buf.indexOf("\n\n")) >= 0) {
        const block = buf.slice(0, cut);
        buf = buf.slice(cut + 2);
        let kind = "message";
        const data = [];
        for (const line of block.split("\n")) {
          if (line.startsWith("event:")) kind = line.slice(6).trim();
          else if (line.startsWith("data:")) data.push(line.slice(5).replace(/^ /, ""));
        }
        if (data.length === 0) continue;
        const v = JSON.parse(data.join("\n"));
        if (kind === "error") {
          logLine("stopped: " + v.error.code + ": " + v.error.message);
          say("Session " + id + ": " + v.error.message, true);
        } else {
          onEvent(v);
        }
      }
    }
    // The stream ended: the session finished, paused or was aborted. Show where it stands.
    showSummary(await api("GET", sessionPath(id)));
    await loadSessions();
  } catch (e) {
    if (e.name !== "AbortError") say(e.message, true);
  } finally {
    if (watching && watching.id === id) watching = null;
  }
}

async function control(which) {
  const id = $("live-id").textContent;
  if (!id) return;
  try {
    const s = await api("POST", sessionPath(id) + "/" + which, {});
    showSummary(s);
    say("Session " + id + ": " + which + " requested.");
    if (which === "resume" && !watching) watch(id);
  } catch (e) {
    say(e.message, true);
  }
}

// ---- reports ----

async function showReport(path, title) {
  try {
    const r = await fetch(path, { headers: headers() });
    const text = await r.text();
    if (!r.ok) {
      let msg = "HTTP " + r.status;
      try { const v = JSON.parse(text); msg = v.error.code + ": " + v.error.message; } catch (_) {}
      throw new Error(msg);
    }
    $("report-section").hidden = false;
    $("report-title").textContent = title;
    const frame = $("report");
    // The report is self-contained (inline CSS and SVG, no script): a sandboxed frame that
    // may run no script; same-origin only so the page (and its test) can read what it shows.
    frame.setAttribute("sandbox", "allow-same-origin");
    frame.srcdoc = text;
    const a = $("report-download");
    if (a.href) URL.revokeObjectURL(a.href);
    a.href = URL.createObjectURL(new Blob([text], { type: "text/html" }));
    a.download = title.replace(/[^A-Za-z0-9._-]+/g, "_") + ".html";
    $("report-section").scrollIntoView();
  } catch (e) {
    say(e.message, true);
  }
}

// ---- forms ----

$("token-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  sessionStorage.setItem(TOKEN_KEY, $("token").value.trim());
  $("token").value = "";
  refresh();
});
$("forget-token").addEventListener("click", () => {
  sessionStorage.removeItem(TOKEN_KEY);
  refresh();
});

$("enrol-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const f = new FormData(ev.target);
  const body = {
    participant_id: f.get("participant_id"),
    code: f.get("code"),
    group: f.get("group"),
    ue_fma_total: Number(f.get("ue_fma_total") || 0),
  };
  if (f.get("affected_side")) body.affected_side = f.get("affected_side");
  try {
    const v = await api("POST", "/api/v1/participants", body);
    say("Participant " + v.participant_id + (v.created ? " enrolled." : " was already enrolled."));
    $("start-participant").value = v.participant_id;
    await loadParticipants();
  } catch (e) {
    say(e.message, true);
  }
});

$("start-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const f = new FormData(ev.target);
  const body = {
    participant_id: f.get("participant_id"),
    protocol: f.get("protocol") || "",
    visit: Number(f.get("visit") || 1),
    seed: Number(f.get("seed") || 0),
    session_id: f.get("session_id") || "",
    schedule_only: f.get("schedule_only") === "on",
  };
  // The demo block (no protocol) takes its repetitions; a protocol fixes its own.
  if (!body.protocol) body.repetitions = Number(f.get("repetitions") || 0);
  try {
    const s = await api("POST", "/api/v1/sessions", body);
    say("Session " + s.session_id + " " + (body.schedule_only ? "scheduled." : "started."));
    showSummary(s);
    await loadSessions();
    watch(s.session_id);
  } catch (e) {
    say(e.message, true);
  }
});

$("pause").addEventListener("click", () => control("pause"));
$("resume").addEventListener("click", () => control("resume"));
$("abort").addEventListener("click", () => control("abort"));
$("open-report").addEventListener("click", () => {
  const id = $("live-id").textContent;
  if (id) showReport(sessionPath(id) + "/report", "session " + id);
});
$("report-close").addEventListener("click", () => { $("report-section").hidden = true; });

refresh();
