// The station page: review, run, confirm, stop, watch live over the websocket, replay records.
"use strict";
const $ = id => document.getElementById(id);
const S = {preview: null, flagged: new Set(), ticks: [], events: [], log: [], tree: null, state: null,
           replay: null, ws: null, messages: 0, images: 0};
const MAX_POINTS = 1500;

async function api(path, body) {
  const r = await fetch(path, body === undefined ? {} : {method: "POST", headers: {"content-type": "application/json"},
                                                          body: JSON.stringify(body)});
  const data = await r.json().catch(() => ({error: "the station answered " + r.status}));
  if (!r.ok) throw new Error(data.error || ("HTTP " + r.status));
  return data;
}

function say(text) { $("message").textContent = text || ""; }
function rowsOf(tbody, rows) { tbody.textContent = ""; for (const cells of rows) {
  const tr = document.createElement("tr"); for (const c of cells) { const td = document.createElement("td");
    td.textContent = c; tr.appendChild(td); } tbody.appendChild(tr); } }

// ------------------------------------------------------------------------------------------ review
function showPreview(p) {
  S.preview = p.valid ? p : null;
  $("errors").textContent = "";
  for (const e of p.errors || []) { const d = document.createElement("div"); d.textContent = e; $("errors").appendChild(d); }
  if (!p.valid) { const d = document.createElement("div"); d.textContent = "plan refused by the validator: it cannot run";
    d.className = "refused"; $("errors").prepend(d); }
  rowsOf($("hits").tBodies[0], (p.hits || []).map(h => [h.id, h.kind, h.score.toFixed(3)]));
  $("prompt").textContent = p.prompt || "";
  $("plan-json").textContent = p.plan ? JSON.stringify(p.plan, null, 2) : "";
  S.flagged = new Set((p.flagged || []).map(f => f.step));
  $("flagged").textContent = "";
  for (const f of p.flagged || []) { const d = document.createElement("div"); d.className = "flag-step";
    d.textContent = `⚠ [${f.step}] ${f.describe}: ${f.risks.join("; ")}`; $("flagged").appendChild(d); }
  S.tree = p.tree; drawTree($("tree"), p.tree, S.flagged);
  $("tree-info").textContent = p.valid ? `preview ${p.id} (planned in ${((p.timings_s || {}).total || 0).toFixed(2)} s)` : "";
  updateButtons();
}

async function plan(body) {
  say("planning …");
  try { showPreview(await api("/api/plan", body)); say(""); } catch (e) { say(e.message); }
}

function updateButtons() {
  const run = S.state && S.state.run;
  $("run").disabled = !S.preview || !!run;
  $("plan").disabled = !!run; $("validate").disabled = !!run;
  $("replan").disabled = !S.preview || !S.preview.instruction || !!run;
}

// ------------------------------------------------------------------------------------------ live
function onState(st) {
  S.state = st;
  const phase = st.run ? st.run.phase : "idle";
  $("phase").textContent = st.run ? `${phase}: ${st.run.id}` : (st.last ? `idle — last run ${st.last.status}` : "idle");
  $("phase").className = "badge " + phase;
  $("pages").textContent = `${st.pages} page(s) open`;
  const q = st.question;
  $("question").hidden = !q;
  if (q) { $("question-text").textContent = q.question; $("question").dataset.id = q.id; }
  if (st.settings && !$("scene").options.length) {
    for (const name of st.settings.scenes || [st.settings.scene]) { const o = document.createElement("option");
      o.value = o.textContent = name; $("scene").appendChild(o); }
    $("scene").value = st.settings.scene; $("confirm").checked = !!st.settings.confirm;
  }
  updateButtons();
}

function onTick(m) {
  S.ticks.push(m); if (S.ticks.length > MAX_POINTS) S.ticks.splice(0, S.ticks.length - MAX_POINTS);
  for (const e of m.events || []) addEvent($("events"), e);
  $("step").textContent = m.step ? `tick ${m.tick}  t=${m.t.toFixed(2)} s  ${m.step}` : "";
  $("live-info").textContent = `sim t=${m.t.toFixed(2)} s, tick ${m.tick}, TCP z ${m.tcp_mm[2].toFixed(0)} mm`;
  $("live-info").dataset.tick = m.tick; $("live-info").dataset.z = m.tcp_mm[2];
  schedulePlots();
}

let plotPending = false;
function schedulePlots() {
  if (plotPending) return; plotPending = true;
  requestAnimationFrame(() => { plotPending = false; livePlots(S.ticks); });
}

function livePlots(ticks) {
  if (!ticks.length) return;
  const caps = ticks[ticks.length - 1].caps;
  drawPlot($("plot-tcp"), [{points: ticks.map(m => [m.t, m.tcp_speed])}], {cap: caps.tcp_mm_s});
  drawPlot($("plot-joints"), [0, 1, 2, 3, 4, 5].map(j => ({points: ticks.map(m => [m.t, m.joint_speeds[j]])})),
           {cap: caps.joint_deg_s});
  drawPlot($("plot-gripper"), [{points: ticks.map(m => [m.t, m.gripper_width_mm])},
                               {points: ticks.map(m => [m.t, m.gripper_load])}], {});
}

function addEvent(list, e) {
  const li = document.createElement("li");
  const rest = Object.entries(e).filter(([k]) => k !== "t" && k !== "event").map(([k, v]) =>
    `${k}=${typeof v === "object" ? JSON.stringify(v) : v}`).join(" ");
  li.textContent = `${Number(e.t).toFixed(2)}s ${e.event} ${rest}`; li.dataset.event = e.event;
  list.appendChild(li); list.scrollTop = list.scrollHeight;
}

function worldRows(tbody, rows) {
  rowsOf(tbody, rows.map(r => [r.label, r.position_mm.map(v => v.toFixed(0)).join(", "), r.confidence.toFixed(2),
                               r.age_s === undefined ? (r.stale ? "stale" : "") : r.age_s.toFixed(1),
                               r.stale ? "stale" : "fresh"]));
}

function onImage(m) {
  S.images++;
  const img = new Image();
  img.onload = () => {
    const c = $("camera"), ctx = c.getContext("2d"), sx = c.width / m.width, sy = c.height / m.height;
    ctx.drawImage(img, 0, 0, c.width, c.height);
    ctx.strokeStyle = "#0f0"; ctx.lineWidth = 2; ctx.font = "12px sans-serif"; ctx.fillStyle = "#0f0";
    for (const tag of m.tags) {
      ctx.beginPath(); tag.corners.forEach(([u, v], i) => i ? ctx.lineTo(u * sx, v * sy) : ctx.moveTo(u * sx, v * sy));
      ctx.closePath(); ctx.stroke();
      ctx.fillText(tag.label || ("tag " + tag.id), tag.corners[3][0] * sx, tag.corners[3][1] * sy - 3);
    }
    $("camera-info").textContent = `eye-in-hand camera, t=${m.t.toFixed(2)} s, tags: ${m.tags.map(t => t.label || t.id).join(", ") || "none"}`;
    $("camera").dataset.tags = m.tags.length;
  };
  img.src = "data:image/jpeg;base64," + m.jpeg;
}

function onMessage(m) {
  S.messages++;
  switch (m.type) {
    case "state": onState(m); break;
    case "history":
      S.ticks = m.ticks.slice(-MAX_POINTS); $("events").textContent = "";
      for (const e of m.events) addEvent($("events"), e);
      $("log").textContent = m.log.join("\n"); schedulePlots(); break;
    case "tree": S.tree = m.tree; drawTree($("tree"), m.tree, S.flagged);
      $("tree-info").textContent = `live, tick ${m.tick}, t=${m.t.toFixed(2)} s`; break;
    case "tick": onTick(m); break;
    case "world": worldRows($("world").tBodies[0], m.rows); break;
    case "image": onImage(m); break;
    case "log": $("log").textContent += m.line + "\n"; $("log").scrollTop = $("log").scrollHeight; break;
    case "done": say(`run ${m.record} ended: ${m.status}${m.reason ? " — " + m.reason : ""}`);
      $("message").dataset.done = m.status; loadRecords(); break;
  }
}

function connect() {
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
  S.ws = ws;
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "badge on"; };
  ws.onmessage = ev => onMessage(JSON.parse(ev.data));
  ws.onclose = () => { $("conn").textContent = "offline"; $("conn").className = "badge off"; setTimeout(connect, 1000); };
}

// ------------------------------------------------------------------------------------------ replay
async function loadRecords() {
  try {
    const d = await api("/api/records"), sel = $("records"), keep = sel.value;
    sel.textContent = "";
    for (const r of d.records) { const o = document.createElement("option"); o.value = r.name;
      o.textContent = `${r.name} — ${r.status || "incomplete"}${r.instruction ? ": " + r.instruction : ""}`; sel.appendChild(o); }
    if (keep) sel.value = keep;
  } catch (e) { say(e.message); }
}

async function openRecord(name) {
  try { S.replay = await api("/api/records/" + encodeURIComponent(name)); } catch (e) { say(e.message); return; }
  const r = S.replay, s = r.summary;
  $("record-info").textContent = s ? `${s.status}: ${s.instruction || s.plan_file || ""} — ${s.reason || ""} (${s.ticks} ticks, ${s.sim_time_s} s)`
                                   : "incomplete record (no summary: the run was cut short)";
  $("timeline").max = Math.max(0, r.timeline.length - 1); $("timeline").value = 0;
  $("marks").textContent = "";
  const tEnd = r.timeline.length ? r.timeline[r.timeline.length - 1].t || 1 : 1;
  for (const m of r.timeline) { const sp = document.createElement("span"); sp.style.left = (100 * m.t / tEnd) + "%";
    sp.className = m.changed.some(c => c.status === "FAILURE") ? "FAILURE" : ""; sp.title = `tick ${m.tick}`;
    $("marks").appendChild(sp); }
  const cov = r.coverage.leaves;
  $("coverage").innerHTML = "";
  const p = document.createElement("div");
  p.textContent = `leaves: ${cov.ran} ran, ${cov.failed} failed, ${cov.never} never reached`; p.id = "coverage-summary";
  $("coverage").appendChild(p);
  for (const n of r.coverage.nodes.filter(n => n.kind === "leaf")) { const d = document.createElement("div");
    d.className = "cov-" + n.coverage; d.textContent = `${n.coverage.padEnd(6)} ${n.name}`; $("coverage").appendChild(d); }
  const v = $("video");
  if (r.videos.length) { v.src = `/api/records/${encodeURIComponent(r.name)}/${encodeURIComponent(r.videos[0])}`; v.hidden = false; }
  else { v.hidden = true; v.removeAttribute("src"); }
  showTick(0);
}

function showTick(i) {
  const r = S.replay; if (!r || !r.timeline.length) return;
  const m = r.timeline[i], last = i === r.timeline.length - 1;
  // snapshot times are rounded to the ms; the last position shows the run to its end (the retreat after a Stop)
  const t = last ? Infinity : m.t + 5e-4;
  $("r-at").textContent = `snapshot ${i + 1}/${r.timeline.length}: tick ${m.tick}, t=${m.t.toFixed(2)} s, ${m.status}${last ? " (to the end)" : ""}`;
  $("r-at").dataset.tick = m.tick;
  $("r-changed").textContent = "changed: " + m.changed.map(c => `${c.name} → ${c.status}`).join("; ");
  drawTree($("r-tree"), r.trees[i], new Set());
  const cols = r.trace.columns, rows = r.trace.rows.filter(row => row[0] <= t);
  const c = name => cols.indexOf(name), caps = (r.summary || {}).safety ? r.summary.safety.caps : {};
  const jointSpeeds = j => rows.map((row, k) => [row[0], k ? Math.abs(row[c("q" + (j + 1) + "_deg")] -
      rows[k - 1][c("q" + (j + 1) + "_deg")]) / Math.max(1e-6, row[0] - rows[k - 1][0]) : 0]);
  drawPlot($("r-plot-tcp"), [{points: rows.map(row => [row[0], row[c("tcp_speed_mm_s")]])}], {cap: caps.max_tcp_speed_mm_s});
  drawPlot($("r-plot-joints"), [0, 1, 2, 3, 4, 5].map(j => ({points: jointSpeeds(j)})), {cap: caps.max_joint_speed_deg_s});
  drawPlot($("r-plot-gripper"), [{points: rows.map(row => [row[0], row[c("gripper_width_mm")]])},
                                 {points: rows.map(row => [row[0], row[c("gripper_load")]])}], {});
  $("r-events").textContent = "";
  for (const e of r.events.filter(e => e.t <= t)) addEvent($("r-events"), e);
  const w = r.world.filter(s => s.t <= t);
  worldRows($("r-world").tBodies[0], w.length ? w[w.length - 1].rows : []);
}

// ------------------------------------------------------------------------------------------ wiring
$("plan").onclick = () => plan({instruction: $("instruction").value, scene: $("scene").value});
$("validate").onclick = () => plan({plan: $("plan-text").value, scene: $("scene").value});   // a plan, not an instruction
$("replan").onclick = async () => { if (!S.preview) return; say("replanning …");
  try { showPreview(await api("/api/replan", {preview: S.preview.id})); say(""); } catch (e) { say(e.message); } };
$("run").onclick = async () => { if (!S.preview) return;
  S.ticks = []; $("events").textContent = ""; $("log").textContent = ""; delete $("message").dataset.done;
  try { onState(await api("/api/run", {preview: S.preview.id, confirm: $("confirm").checked, film: $("film").checked}));
        say("running " + S.preview.id); }
  catch (e) { say(e.message); } };
$("stop").onclick = async () => { try { const st = await api("/api/stop", {}); onState(st);
  say(st.stopped ? "stop requested: cancel, hold, retreat to the safe height" : "nothing is running"); } catch (e) { say(e.message); } };
$("confirm-yes").onclick = () => api("/api/confirm", {question: $("question").dataset.id, yes: true}).catch(e => say(e.message));
$("confirm-no").onclick = () => api("/api/confirm", {question: $("question").dataset.id, yes: false}).catch(e => say(e.message));
$("refresh").onclick = loadRecords;
$("open").onclick = () => $("records").value && openRecord($("records").value);
$("timeline").oninput = () => showTick(Number($("timeline").value));
for (const b of document.querySelectorAll(".tabs button")) b.onclick = () => {
  for (const o of document.querySelectorAll(".tabs button")) o.classList.toggle("active", o === b);
  for (const t of document.querySelectorAll("main.tab")) t.hidden = t.id !== b.dataset.tab;
  if (b.dataset.tab === "replay") loadRecords();
};
$("instruction").addEventListener("keydown", e => { if (e.key === "Enter" && !e.shiftKey) { e.preventDefault(); $("plan").click(); } });
api("/api/state").then(onState).catch(e => say(e.message));
connect();
