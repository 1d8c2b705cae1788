// The operator panel: state from /api/events (server-sent events), commands by POST /api/ACTION.
"use strict";
const token = new URLSearchParams(location.search).get("token") || "";
const $ = (id) => document.getElementById(id);
const whoInput = $("who");
whoInput.value = localStorage.getItem("screwdrive.who") || "";
whoInput.addEventListener("change", () => localStorage.setItem("screwdrive.who", whoInput.value.trim()));
let state = null;
const imageSeq = {};

function text(el, value) { el.textContent = value; }
function esc(s) { const d = document.createElement("span"); d.textContent = s == null ? "" : String(s); return d.innerHTML; }
function num(x, digits) { return x == null ? "–" : Number(x).toFixed(digits); }

async function send(action, hole) {
  const who = whoInput.value.trim();
  if (!who) { text($("answer"), "Enter your name first: every action is journaled with who gave it."); whoInput.focus(); return; }
  localStorage.setItem("screwdrive.who", who);
  const headers = { "Content-Type": "application/json", "X-Screwdrive-Panel": "1" };
  if (token) headers["X-Panel-Token"] = token;
  try {
    const r = await fetch("api/" + action, { method: "POST", headers, body: JSON.stringify({ who, hole: hole || "" }) });
    const body = await r.json();
    text($("answer"), (body.ok ? "✓ " : "✗ ") + action + (hole ? " " + hole : "") + ": " + body.message);
  } catch (e) {
    text($("answer"), "✗ " + action + ": the panel cannot be reached (" + e + ")");
  }
}

document.querySelectorAll("#controls button").forEach((b) => b.addEventListener("click", () => {
  if (b.id === "abort") { b.hidden = true; $("abort-confirm").hidden = false; return; }
  if (b.id === "abort-confirm") { b.hidden = true; $("abort").hidden = false; }
  send(b.dataset.action);
}));

function render(s) {
  state = s;
  text($("variant"), s.variant || "");
  const held = s.safety && s.safety.stopped && s.run === "running";
  const run = s.run === "ended" ? "ended: " + s.ended.outcome : (held ? "held: safety stop" : s.run);
  const badge = $("run");
  text(badge, run);
  badge.className = "badge " + (held ? "stopped" : s.run);
  text($("tick"), s.tick);
  text($("time"), num(s.time_s, 1));
  text($("clock"), s.control && s.control.virtual ? "(twin, virtual time ×" + s.control.speed + ")" : "");
  text($("phase"), s.phase || "–");
  text($("problem"), s.problem || "");
  const live = s.run !== "ended" && s.control && s.control.accepting;
  $("pause").disabled = !live || s.control.paused;
  $("resume").disabled = !live || !s.control.paused;
  $("abort").disabled = !live;
  $("acknowledge").disabled = !live;
  $("acknowledge").classList.toggle("attention", !!(s.safety && s.safety.awaiting_ack));
  if (s.run === "ended") text($("answer"), "The run ended (" + s.ended.outcome + "): " + s.ended.message);

  const sf = s.safety || {};
  $("safety").classList.toggle("stopped", !!sf.stopped);
  text($("safety-state"), sf.stopped ? "SAFETY STOP: " + sf.source : "clear");
  text($("safety-holding"), sf.holding || "");
  text($("ack-channels"), (sf.ack_channels || []).join(" · ") || "none");
  $("safety-events").innerHTML = (sf.events || []).map((e) =>
    "<li>" + esc(e.source) + " at " + num(e.started_at, 1) + " s, halted " + num(e.halted_at, 1) +
    " s, cleared " + (e.cleared_at == null ? "<b>not yet</b>" : num(e.cleared_at, 1) + " s") + "</li>").join("");

  $("waiting-for").innerHTML = (s.waiting_for || []).map((w) => "<li>" + esc(w) + "</li>").join("") || "<li>–</li>";

  $("holes").tBodies[0].innerHTML = (s.holes || []).map((h) => {
    const decide = h.result === "operator" && live
      ? '<button data-hole="' + esc(h.id) + '" data-act="retry">Retry</button> ' +
        '<button data-hole="' + esc(h.id) + '" data-act="skip">Skip</button>' : "";
    return '<tr class="' + (h.id === s.current_hole && s.run !== "ended" ? "current" : "") + '"><td>' + esc(h.id) +
      '</td><td class="r-' + esc(h.result) + '">' + esc(h.result) + "</td><td>" + h.attempts + "</td><td>" +
      num(h.torque_nm, 2) + "</td><td>" + num(h.angle_deg, 0) + "</td><td>" + esc(h.code) + "</td><td>" +
      esc(h.message) + "</td><td>" + decide + "</td></tr>";
  }).join("");
  $("holes").querySelectorAll("button[data-hole]").forEach((b) =>
    b.addEventListener("click", () => send(b.dataset.act, b.dataset.hole)));

  const row = $("image-row");
  for (const [name, seq] of Object.entries(s.images || {})) {
    let fig = document.getElementById("img-" + name);
    if (!fig) {
      fig = document.createElement("figure");
      fig.id = "img-" + name;
      fig.innerHTML = "<img alt=''><figcaption></figcaption>";
      if (name === "arm") row.prepend(fig); else row.appendChild(fig);
    }
    if (imageSeq[name] !== seq) {
      imageSeq[name] = seq;
      fig.querySelector("img").src = "api/image/" + name + "?seq=" + seq + (token ? "&token=" + encodeURIComponent(token) : "");
      fig.querySelector("figcaption").textContent = (name === "arm" ? "arm camera: detected holes (green), CAD holes (orange)"
        : name.replace("station-", "station camera ") + ": part box, top edge") + " · frame " + seq;
    }
  }

  $("tree").innerHTML = (s.tree || []).map((n) =>
    '<li style="padding-left:' + (n.depth * 1.1) + 'em"><span class="s-' + n.status + '">' + n.status.padEnd(8, "\u00a0") +
    "</span> " + esc(n.name) + (n.feedback ? ' <span class="small">— ' + esc(n.feedback) + "</span>" : "") + "</li>").join("");
}

function connect() {
  const es = new EventSource("api/events" + (token ? "?token=" + encodeURIComponent(token) : ""));
  es.onmessage = (ev) => render(JSON.parse(ev.data));
  es.onerror = () => {
    es.close();
    if (state && state.run === "ended") return;
    text($("answer"), "connection to the cell lost; retrying…");
    setTimeout(connect, 1000);
  };
}
connect();
