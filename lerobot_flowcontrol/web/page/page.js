// The live steering page: real keydown / keyup events to the server, camera frames and status back.
// Plain JS, no build step. The server is lerobot_flowcontrol/web/server.py.
"use strict";

const MODE = document.body.dataset.mode; // "play" or "source"
const token = new URLSearchParams(location.search).get("token");
const wsUrl = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws${token ? `?token=${encodeURIComponent(token)}` : ""}`;
// Keys the browser would otherwise act on (scrolling, focus moves).
const CAPTURED = new Set(["ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight", "Space", "ShiftLeft", "ShiftRight",
  "ControlLeft", "ControlRight"]);
const SETTINGS = ["tau", "perturb_steps", "escalation", "mode", "speed", "key_frame"];

let ws = null;
let role = "viewer";
let framesShown = 0;
let cameras = [];
const images = [];
const urls = [];
const down = new Set();

const $ = (id) => document.getElementById(id);

function send(msg) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(msg));
}

function releaseAll(why) {
  down.clear();
  send({ type: "release", why });
}

function connect() {
  ws = new WebSocket(wsUrl);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => { $("connection").textContent = "online"; $("connection").className = "badge online"; };
  ws.onclose = () => {
    $("connection").textContent = "offline"; $("connection").className = "badge";
    down.clear();
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") onStatus(JSON.parse(ev.data));
    else onFrame(new Uint8Array(ev.data));
  };
}

function cameraImage(i) {
  if (!images[i]) {
    const fig = document.createElement("figure");
    const img = document.createElement("img");
    img.id = `camera-${i}`;
    img.alt = cameras[i] || `camera ${i}`;
    const cap = document.createElement("figcaption");
    cap.textContent = cameras[i] || `camera ${i}`;
    fig.append(img, cap);
    $("cameras").append(fig);
    images[i] = img;
  }
  return images[i];
}

function onFrame(bytes) {
  const i = bytes[0];
  const url = URL.createObjectURL(new Blob([bytes.subarray(1)], { type: "image/jpeg" }));
  const img = cameraImage(i);
  img.onload = () => { framesShown += 1; $("frames-shown").textContent = String(framesShown); };
  img.src = url;
  if (urls[i]) URL.revokeObjectURL(urls[i]);
  urls[i] = url;
}

function fmtCounts(c) {
  if (!c) return "-";
  const parts = Object.entries(c).map(([k, v]) => `${k} ${v}`);
  return parts.length ? parts.join(", ") : "-";
}

function onStatus(s) {
  role = s.role;
  $("role").textContent = role === "controller" ? "you control" : "read-only: another page controls";
  $("role").className = `badge ${role}`;
  if (s.cameras) {
    cameras = s.cameras;
    cameras.forEach((name, i) => { const img = cameraImage(i); img.alt = name; img.nextSibling.textContent = name; });
  }
  $("held").textContent = (s.held && s.held.length) ? s.held.join(" + ") : "-";
  if ("episode" in s) $("episode").textContent = `${s.episode} (seed ${s.seed})`;
  if ("time_s" in s) $("episode-time").textContent = `${s.time_s.toFixed(1)} s`;
  const res = $("result");
  if (s.result) {
    res.textContent = s.result;
    res.className = s.success ? "result-success" : (s.result === "running" ? "" : "result-failure");
  }
  if ("alignment" in s) $("alignment").textContent = s.alignment === null ? "-" : s.alignment.toFixed(2);
  if ("level" in s) {
    // The escalation level: how much harder the keys push while the robot does not follow them.
    $("level").value = s.level;
    $("level-text").textContent = s.level > 0 && s.level_k !== undefined && s.level_k !== null
      ? `${s.level.toFixed(2)} (K ${s.level_k})` : s.level.toFixed(2);
    document.body.dataset.level = String(s.level);
  }
  $("counts-steered").textContent = fmtCounts(s.counts_steered);
  $("counts-unsteered").textContent = fmtCounts(s.counts_unsteered);
  $("paused").hidden = !s.paused;
  for (const k of SETTINGS) {
    const el = $(k);
    if (el && k in s && document.activeElement !== el) {
      if (el.type === "checkbox") el.checked = Boolean(s[k]); else el.value = s[k];
    }
  }
  if ("speed" in s) $("speed-value").textContent = Number(s.speed).toFixed(2);
  document.body.dataset.tcpY = s.tcp_y === undefined ? "" : String(s.tcp_y);
  document.body.dataset.reached = s.reached || "";
  document.body.dataset.step = s.step === undefined ? "" : String(s.step);
  document.body.dataset.steered = s.steered_steps === undefined ? "" : String(s.steered_steps);
  document.body.dataset.role = role;
}

function onKey(ev, isDown) {
  // Typing a number steers nothing, but a key held before the field took focus still lets go.
  const typing = ev.target && ev.target.tagName === "INPUT" && ev.target.type === "number";
  if (typing && (isDown || !down.has(ev.code))) return;
  if (CAPTURED.has(ev.code)) ev.preventDefault();
  if (ev.repeat) return; // a held key is one press, however long
  if (role !== "controller") return;
  if (isDown) down.add(ev.code); else down.delete(ev.code);
  send({ type: "key", code: ev.code, down: isDown, t: Date.now() });
}

window.addEventListener("keydown", (ev) => onKey(ev, true));
window.addEventListener("keyup", (ev) => onKey(ev, false));
window.addEventListener("blur", () => releaseAll("lost focus"));
document.addEventListener("focusin", (ev) => { if (ev.target.tagName === "INPUT" || ev.target.tagName === "SELECT") releaseAll("a setting took the focus"); });
document.addEventListener("visibilitychange", () => { if (document.hidden) releaseAll("was hidden"); });
window.addEventListener("pagehide", () => releaseAll("was closed"));
setInterval(() => send({ type: "hb" }), 100);

for (const k of SETTINGS) {
  const el = $(k);
  if (!el) continue;
  el.addEventListener("change", () => {
    const v = el.type === "checkbox" ? el.checked : (el.type === "number" || el.type === "range" ? Number(el.value) : el.value);
    send({ type: "settings", [k]: v });
    el.blur();
  });
}

connect();
