// The feeding app's page: one WebSocket to feeding-app (services/app/web.py), the state in plain words,
// the controls by pointer, keyboard (Tab, Enter/Space, Escape = stop) or one switch (scanning).
"use strict";

const LOST_AFTER_MS = 1000; // no state message for this long: the link is lost, nothing is shown as current
const SCAN_MS = Number(new URLSearchParams(location.search).get("scan")) || 1500; // ms per scanned control
const $ = (id) => document.getElementById(id);

let ws = null;
let lastMessage = 0;
let nextId = 1;
let limits = { speed_min: 1, distance_min: 0.02, distance_max: 0.02 };
let needsPassword = false; // a reset asks for the operator's password (the app runs in secure mode)
let current = null; // the latest state message
// A preference asked for and not yet shown in a state message: the next step goes on from it (two quick presses
// of Slower are two steps, not one step sent twice from the same stale state).
const asked = { speed_scale: null, mouth_distance: null };
let scanning = false;
let scanIndex = -1;
let scanTimer = null;

function connect() {
  ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onmessage = (event) => {
    const msg = JSON.parse(event.data);
    lastMessage = performance.now();
    if (msg.type === "hello") {
      limits = msg.limits;
      needsPassword = msg.reset_needs_password === true; // secure mode: the operator's credential
      $("operator").hidden = !needsPassword;
    }
    else if (msg.type === "state") show(msg);
    else if (msg.type === "reply") {
      $("reply").textContent = (msg.ok ? "" : "Not done: ") + msg.message;
      if (!msg.ok) forgetAsked(); // refused: the state shown is what holds
    }
  };
  ws.onclose = () => { lost(); setTimeout(connect, 1000); };
  ws.onerror = () => ws.close();
}

function linked() {
  return ws !== null && ws.readyState === WebSocket.OPEN && performance.now() - lastMessage < LOST_AFTER_MS;
}

function forgetAsked() {
  asked.speed_scale = null;
  asked.mouth_distance = null;
}

function lost() {
  // Never a stale "ok": every field that came from the robot reads unknown while the link is down.
  current = null;
  forgetAsked();
  const link = $("link");
  link.className = "link lost";
  link.textContent = "Connection lost: the robot's state is unknown. Use the robot's emergency stop if needed.";
  $("robot").textContent = "Robot state unknown: no connection";
  setSafety("unknown", "Safety state unknown: no connection");
  $("progress").textContent = "Progress: unknown";
  $("bar-fill").style.width = "0";
  $("force-est").textContent = "unknown";
  $("force-true").textContent = "unknown";
  $("speed").textContent = "Speed unknown";
  $("distance").textContent = "Distance unknown";
}

function setSafety(state, text) {
  const el = $("safety");
  el.className = `safety ${state}`;
  if (el.textContent !== text) el.textContent = text;
}

function newtons(value) {
  return value === null || value === undefined ? "unknown" : `${value.toFixed(1)} N`;
}

function show(s) {
  current = s;
  for (const key of Object.keys(asked)) {
    if (asked[key] !== null && s[key] !== null && Math.abs(s[key] - asked[key]) < 1e-6) asked[key] = null;
  }
  const link = $("link");
  link.className = "link ok";
  link.textContent = "Connected";
  if ($("robot").textContent !== s.robot) $("robot").textContent = s.robot;
  setSafety(s.safety, s.safety_text);
  const pct = s.progress === null ? null : Math.round(s.progress * 100);
  $("progress").textContent = pct === null ? "Progress: unknown" : `Progress of this move: ${pct} %`;
  $("bar-fill").style.width = pct === null ? "0" : `${pct}%`;
  const limit = s.force_threshold ? ` (limit ${s.force_threshold.toFixed(0)} N)` : "";
  $("force-est").textContent = newtons(s.force_estimated) + (s.force_estimated === null ? "" : limit);
  $("force-true").textContent = newtons(s.force_true);
  $("speed").textContent = s.speed_scale === null ? "Speed unknown" : `Speed ${Math.round(s.speed_scale * 100)} %`;
  $("distance").textContent = s.mouth_distance === null ? "Distance unknown"
    : `Spoon stops ${(s.mouth_distance * 100).toFixed(1)} cm from the lips`;
  const paused = s.state === "paused";
  const pause = $("pause");
  pause.dataset.do = paused ? "resume" : "pause";
  pause.textContent = paused ? "Resume" : "Pause";
}

function send(command) {
  // Sent whenever the socket is open (a stop must not wait for the next state message); shown as lost meanwhile.
  if (ws === null || ws.readyState !== WebSocket.OPEN) {
    $("reply").textContent = "Not sent: no connection to the robot.";
    return;
  }
  const sentAt = Date.now(); // wall ms: the server logs how long the command took to reach it
  if (command.do === "stop") window.feedingStopAt = sentAt; // bench/app.py reads the press time here
  ws.send(JSON.stringify({ type: "command", id: nextId++, sent_at: sentAt, ...command }));
}

function clamp(x, lo, hi) { return Math.min(hi, Math.max(lo, x)); }

function act(what) {
  const s = current;
  switch (what) {
    case "bite": case "pause": case "resume": case "stop": case "home":
      send({ do: what }); break;
    case "reset":
      $("confirm").showModal(); restartScan(); break;
    case "confirm-yes":
      $("confirm").close(); send(resetCommand()); restartScan(); break;
    case "confirm-no":
      $("confirm").close(); $("reply").textContent = "Reset cancelled."; restartScan(); break;
    case "slower": case "faster": {
      const now = asked.speed_scale ?? (s && s.speed_scale !== null ? s.speed_scale : 1);
      const want = clamp(Math.round((now + (what === "faster" ? 0.1 : -0.1)) * 10) / 10, limits.speed_min, 1);
      asked.speed_scale = want;
      send({ do: "speed", value: want }); break;
    }
    case "closer": case "farther": {
      const now = asked.mouth_distance ?? (s && s.mouth_distance !== null ? s.mouth_distance : limits.distance_min);
      const step = what === "farther" ? 0.005 : -0.005;
      const want = clamp(Math.round((now + step) * 1000) / 1000, limits.distance_min, limits.distance_max);
      asked.mouth_distance = want;
      send({ do: "distance", value: want }); break;
    }
    case "scanning":
      setScanning(!scanning); break;
  }
}

function resetCommand() {
  const command = { do: "reset", confirmed: true };
  if (needsPassword) {
    command.password = $("operator-password").value;
    $("operator-password").value = ""; // kept nowhere on the page
  }
  return command;
}

// -- switch scanning: the highlight steps through the controls; the switch (Space or Enter) chooses one

function scanList() {
  const dialog = $("confirm");
  const root = dialog.open ? dialog : $("controls");
  return Array.from(root.querySelectorAll("button"));
}

function highlight(i) {
  const list = scanList();
  document.querySelectorAll("button.scanned").forEach((b) => b.classList.remove("scanned"));
  scanIndex = list.length ? (i + list.length) % list.length : -1;
  if (scanIndex >= 0) {
    list[scanIndex].classList.add("scanned");
    list[scanIndex].focus();
  }
}

function restartScan() {
  if (!scanning) return;
  clearInterval(scanTimer);
  highlight(0);
  scanTimer = setInterval(() => highlight(scanIndex + 1), SCAN_MS);
}

function setScanning(on) {
  scanning = on;
  const b = $("scanning");
  b.setAttribute("aria-pressed", String(on));
  b.textContent = `Switch scanning: ${on ? "on" : "off"}`;
  clearInterval(scanTimer);
  if (on) restartScan();
  else document.querySelectorAll("button.scanned").forEach((x) => x.classList.remove("scanned"));
}

document.addEventListener("keydown", (event) => {
  if (event.key === "Escape") {
    // A stop from anywhere; in the reset dialog Escape cancels it (the dialog's own behaviour) and stops.
    event.preventDefault();
    if ($("confirm").open) $("confirm").close();
    act("stop");
    return;
  }
  if (scanning && (event.key === " " || event.key === "Enter") && event.target.tagName !== "INPUT") {
    event.preventDefault();
    const list = scanList();
    if (scanIndex >= 0 && scanIndex < list.length) {
      const chosen = list[scanIndex];
      $("reply").textContent = `Chosen: ${chosen.textContent}`; // what the switch chose, announced
      act(chosen.dataset.do);
    }
  }
});

document.querySelectorAll("button[data-do]").forEach((b) => {
  b.addEventListener("click", (event) => {
    if (scanning && event.detail === 0) return; // a key press in scanning mode is the switch (keydown above)
    act(b.dataset.do);
  });
});

setInterval(() => { if (!linked() && current !== null) lost(); }, 200);

function refreshScene() {
  const img = $("scene");
  const next = new Image();
  next.onload = () => { img.src = next.src; $("scene-note").textContent = ""; setTimeout(refreshScene, 1000); };
  next.onerror = () => { $("scene-note").textContent = "Scene view not available yet."; setTimeout(refreshScene, 2000); };
  next.src = `/scene.png?t=${Date.now()}`;
}

lost();
connect();
refreshScene();
