// optcal capture: the page. Talks to the JSON API of the server that served it (token in the
// X-Optcal-Token header); every control is a native button, link or input, so all of it
// works by keyboard (Tab, Shift+Tab, Enter, Space).
"use strict";

const token = new URLSearchParams(window.location.search).get("token") || "";
const $ = (id) => document.getElementById(id);
const svgNS = "http://www.w3.org/2000/svg";

let state = null;      // the last GET /api/state
let target = null;     // key {placement, hole, plane, touch} of a flagged touch to re-touch, or null
let busy = false;      // a POST in flight
let pollTimer = null;

async function api(path, body) {
  const options = { headers: { "X-Optcal-Token": token } };
  if (body !== undefined) {
    options.method = "POST";
    options.headers["Content-Type"] = "application/json";
    options.body = JSON.stringify(body);
  }
  const response = await fetch(path, options);
  let doc = null;
  try { doc = await response.json(); } catch (e) { doc = null; }
  if (!response.ok) {
    throw new Error((doc && doc.error) || `${response.status} ${response.statusText}`);
  }
  return doc;
}

// a face touch (the probe resting on a face) has a plane id and an empty hole
const where = (t) => t.plane ? `face ${t.plane}` : `hole ${t.hole}`;
const sameKey = (a, b) => a && b && a.placement === b.placement && String(a.hole) === String(b.hole)
  && String(a.plane || "") === String(b.plane || "") && a.touch === b.touch;
const keyOf = (t) => ({ placement: t.placement, hole: t.hole, plane: t.plane || "", touch: t.touch });
const label = (t) => `placement ${t.placement}, ${where(t)}, touch ${t.touch}`;
const fmt = (v, digits) => (v === null || v === undefined) ? "" : Number(v).toFixed(digits);

function current() {
  if (!state) return null;
  if (target) {
    const t = state.touches.find((x) => sameKey(x, target));
    if (t) return t;
    target = null;
  }
  return state.next ? state.touches.find((x) => sameKey(x, state.next)) : null;
}

function setMessage(text, kind) {
  const m = $("message");
  m.textContent = text;
  m.className = "message" + (kind ? " " + kind : "");
}

// ------------------------------------------------------------------- rendering
function render() {
  if (!state) return;
  const t = current();
  const names = state.robot.joints;
  const units = state.robot.units;
  const unitText = [...new Set(units)].join(", ");
  $("files").textContent = `${state.files.plan} \u2192 ${state.files.data}`;
  $("source").textContent = `Readings: ${state.source.label}`;
  $("reading-label").textContent = `Joint readings ${names[0]}..${names[names.length - 1]} (${unitText})`;

  // the touch
  const box = $("where");
  box.replaceChildren();
  if (t) {
    $("touch-title").textContent = target ? "Touch again (flagged)" : "Next touch";
    const perHole = state.touches.filter((x) => x.placement === t.placement && where(x) === where(t)).length;
    const slot = t.plane ? ["Face", t.plane] : ["Hole", t.hole];
    for (const [name, value] of [["Placement", t.placement], slot, ["Touch", `${t.touch} of ${perHole}`]]) {
      const span = document.createElement("span");
      span.append(`${name} `);
      const strong = document.createElement("strong");
      strong.textContent = value;
      span.append(strong);
      box.append(span);
    }
    if (t.plane) {
      const span = document.createElement("span");
      span.className = "step";
      span.textContent = `Rest the probe on face ${t.plane}`;
      box.append(span);
    }
    if (target) {
      const span = document.createElement("span");
      span.className = "retouch";
      span.textContent = "re-touch";
      box.append(span);
    }
  } else {
    $("touch-title").textContent = "Every planned touch is recorded";
    const span = document.createElement("span");
    span.textContent = state.flags.length ? "Touch the flagged ones again, or finish." : "Finish to calibrate.";
    box.append(span);
  }
  renderPlanned(t, names, units);
  drawView(t);
  const free = Boolean(t);
  $("reading").disabled = !free || busy;
  $("record").disabled = !free || busy;
  const src = $("record-source");
  src.hidden = !state.source.reads;
  src.disabled = !free || busy;
  src.textContent = state.source.kind === "sim" ? "Read from the simulator" : "Read from the robot";
  $("back-to-next").hidden = !target;

  // progress
  const flagged = state.flags.length;
  $("progress-text").textContent = `${state.done} of ${state.total} touches recorded` +
    (flagged ? `, ${flagged} flagged` : "");
  $("progress-bar").max = state.total;
  $("progress-bar").value = state.done;
  renderGrid(t);
  $("check-note").textContent = state.check.note ? state.check.note :
    (state.check.limit_mm ? `Checked on a quick fit of placement(s) ${state.check.fitted_placements.join(", ")}: ` +
      `a touch more than ${fmt(state.check.limit_mm, 2)} mm from its hole is flagged.` : "");
  renderFlags();
  renderCalibration();
}

function renderPlanned(t, names, units) {
  const body = $("planned-body");
  body.replaceChildren();
  const unitText = [...new Set(units)].join(", ");
  $("planned-caption").textContent = `Planned joints (${unitText})`;
  const reading = t && t.reading;
  $("recorded-head").hidden = !reading;
  names.forEach((name, j) => {
    const row = document.createElement("tr");
    const cells = [name, t ? fmt(t.joints[j], 3) : "\u2013"];
    if (reading) cells.push(fmt(reading[j], 3));
    cells.forEach((text, k) => {
      const cell = document.createElement(k === 0 ? "th" : "td");
      if (k === 0) cell.scope = "row";
      cell.textContent = text;
      row.append(cell);
    });
    body.append(row);
  });
}

function renderGrid(t) {
  const grid = $("grid");
  grid.replaceChildren();
  const placements = [...new Set(state.touches.map((x) => x.placement))];
  for (const p of placements) {
    const row = document.createElement("div");
    row.className = "grid-row";
    const name = document.createElement("span");
    name.className = "name";
    name.textContent = p;
    const holes = document.createElement("div");
    holes.className = "grid-holes";
    row.append(name, holes);
    const mine = state.touches.filter((x) => x.placement === p);
    for (const h of [...new Set(mine.map((x) => x.plane ? where(x) : String(x.hole)))]) {
      const box = document.createElement("span");
      box.className = "grid-hole";
      const id = document.createElement("span");
      id.className = "hole-id";
      id.textContent = h;
      box.append(id);
      for (const x of mine.filter((y) => (y.plane ? where(y) : String(y.hole)) === h)) {
        const cell = document.createElement("span");
        cell.className = "cell" + (x.flagged ? " flagged" : x.recorded ? " done" : "") +
          (t && sameKey(x, t) ? " current" : "");
        box.append(cell);
      }
      holes.append(box);
    }
    grid.append(row);
  }
}

function renderFlags() {
  const list = $("flag-list");
  const focused = document.activeElement && document.activeElement.dataset
    ? document.activeElement.dataset.key : null;
  list.replaceChildren();
  $("no-flags").hidden = state.flags.length > 0;
  $("flags-title").textContent = state.flags.length ? `Flagged (${state.flags.length})` : "Flagged";
  for (const f of state.flags) {
    const item = document.createElement("li");
    const title = document.createElement("div");
    title.className = "flag-title";
    title.textContent = `Placement ${f.placement}, ${where(f)}, touch ${f.touch}`;
    const reason = document.createElement("p");
    reason.className = "reason";
    reason.textContent = f.reason;
    const button = document.createElement("button");
    button.type = "button";
    button.textContent = "Touch again";
    button.dataset.key = JSON.stringify(keyOf(f));
    button.setAttribute("aria-label", `Touch again: ${label(f)}`);
    button.addEventListener("click", () => chooseRetouch(keyOf(f)));
    item.append(title, reason, button);
    list.append(item);
    if (focused && focused === button.dataset.key) button.focus();
  }
}

function renderCalibration() {
  const c = state.calibration;
  const text = $("calibration-text");
  const link = $("report-link");
  const finish = $("finish");
  link.hidden = c.status !== "done";
  finish.disabled = busy || c.status === "running" || state.done === 0;
  switch (c.status) {
    case "running":
      text.textContent = `Identifying the robot from ${c.touches} touches\u2026`;
      break;
    case "done":
      text.textContent = `Calibrated from ${c.touches} touches: residual RMS ${fmt(c.rms_before_mm, 3)} \u2192 ` +
        `${fmt(c.rms_after_mm, 3)} mm. Wrote ${c.files.calibrated} and ${c.files.report}.` +
        (c.outdated ? " Touches were recorded since: finish again to update it." : "");
      finish.textContent = "Calibrate again";
      break;
    case "failed":
      text.textContent = `The identification failed: ${c.error}`;
      finish.textContent = "Try again";
      break;
    default:
      text.textContent = state.done === state.total && !state.flags.length
        ? "All touches recorded." : "Calibrates by itself once every touch is recorded and none is flagged; or finish now with what is recorded.";
      finish.textContent = "Finish and calibrate";
  }
}

// A top view of the plate (plate frame: x to the right, y up) with the holes, the touched
// hole and the stylus: its shaft leans from the hole towards where it comes from.
function drawView(t) {
  const svg = $("plate-view");
  svg.replaceChildren();
  const W = 360, H = 240, pad = 60;
  const plate = state.plate;
  let holes = plate ? plate.holes : [{ id: t ? String(t.hole) : "", x: 0, y: 0 }];
  const xs = holes.map((h) => h.x), ys = holes.map((h) => h.y);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const span = Math.max(x1 - x0, y1 - y0, 1);
  const s = Math.min((W - 2 * pad) / Math.max(x1 - x0, span * 0.25), (H - 2 * pad) / Math.max(y1 - y0, span * 0.25));
  const cx = (W - (x1 - x0) * s) / 2, cy = (H - (y1 - y0) * s) / 2;
  const px = (x) => cx + (x - x0) * s, py = (y) => H - (cy + (y - y0) * s);
  const el = (name, attrs, text) => {
    const e = document.createElementNS(svgNS, name);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    if (text !== undefined) e.textContent = text;
    svg.append(e);
    return e;
  };
  if (plate) {
    el("rect", { x: px(x0) - 22, y: py(y1) - 22, width: (x1 - x0) * s + 44, height: (y1 - y0) * s + 44,
      rx: 8, fill: "#e9edf1", stroke: "#8793a0", "stroke-width": 1.5 });
    // plate axes
    el("line", { x1: 12, y1: H - 12, x2: 42, y2: H - 12, stroke: "#4f5863", "stroke-width": 1.5 });
    el("line", { x1: 12, y1: H - 12, x2: 12, y2: H - 42, stroke: "#4f5863", "stroke-width": 1.5 });
    el("text", { x: 46, y: H - 8, "font-size": 12, fill: "#4f5863" }, "x");
    el("text", { x: 8, y: H - 46, "font-size": 12, fill: "#4f5863" }, "y");
  }
  const here = t ? String(t.hole) : null;
  for (const h of holes) {
    const mine = h.id === here;
    el("circle", { cx: px(h.x), cy: py(h.y), r: mine ? 9 : 6, fill: mine ? "#0b5cad" : "#ffffff",
      stroke: mine ? "#0b5cad" : "#4f5863", "stroke-width": 2 });
    el("text", { x: px(h.x) + 11, y: py(h.y) + 17, "font-size": 13, fill: "#1a1d21",
      "font-weight": mine ? 700 : 400 }, h.id);
  }
  let caption = "";
  const axis = t ? (t.axis_plate || t.axis) : null;
  if (t && axis) {
    const h = holes.find((x) => x.id === here)
      || (t.plane ? { x: (x0 + x1) / 2, y: (y0 + y1) / 2 } : holes[0]);  // a face: its middle
    const lean = [-axis[0], -axis[1]];           // the shaft goes up, away from the tip
    const sinTilt = Math.hypot(lean[0], lean[1]);
    // the dashed circle is the largest tilt the plate allows; the shaft reaches it there
    const maxTilt = plate ? plate.max_tilt_deg * Math.PI / 180 : Math.PI / 4;
    const R = 48;                                  // px, the largest tilt
    const L = R / Math.max(Math.sin(maxTilt), 1e-3);
    el("circle", { cx: px(h.x), cy: py(h.y), r: R, fill: "none", stroke: "#a4262c",
      "stroke-width": 1.2, "stroke-dasharray": "4 4", opacity: 0.7 });
    const ex = px(h.x) + L * lean[0], ey = py(h.y) - L * lean[1];
    el("line", { x1: px(h.x), y1: py(h.y), x2: ex, y2: ey, stroke: "#a4262c", "stroke-width": 5,
      "stroke-linecap": "round" });
    el("circle", { cx: ex, cy: ey, r: 7, fill: "#a4262c" });
    const tilt = t.tilt_deg !== null && t.tilt_deg !== undefined ? t.tilt_deg
      : Math.asin(Math.min(1, sinTilt)) * 180 / Math.PI;
    const frame = t.axis_plate ? "plate" : "world";
    const az = Math.atan2(lean[1], lean[0]) * 180 / Math.PI;
    caption = `Top view of the ${plate ? "plate" : "world"}. Stylus tilted ${fmt(tilt, 0)}\u00b0 from the ` +
      `vertical, its shaft leaning towards ${fmt((az + 360) % 360, 0)}\u00b0 from the ${frame} x axis ` +
      `(red: the shaft seen from above, ending at the flange; dashed: the largest tilt).`;
    el("title", {}, caption);
  }
  $("view-caption").textContent = caption;
}

// ------------------------------------------------------------------- actions
async function refresh() {
  try {
    state = await api("api/state");
    render();
  } catch (e) {
    setMessage(`Cannot reach optcal capture: ${e.message}`, "warn");
  }
}

async function post(body, focusAfter) {
  if (busy) return;
  busy = true;
  render();
  try {
    const answer = await api("api/touch", body);
    const t = answer.touch;
    if (answer.accepted) {
      setMessage(`Recorded ${label(t)}.`, "ok");
      if (target && sameKey(target, t)) target = null;
    } else {
      setMessage(`Recorded ${label(t)}, but flagged: ${answer.flag}`, "warn");
    }
    $("reading").value = "";
  } catch (e) {
    setMessage(`Not recorded: ${e.message}`, "warn");
  } finally {
    busy = false;
  }
  await refresh();
  if (focusAfter && !focusAfter.disabled && !focusAfter.hidden) focusAfter.focus();
}

function touchBody() {
  const t = current();
  return t ? keyOf(t) : null;
}

function chooseRetouch(key) {
  target = key;
  render();
  setMessage(key.plane ? `Rest the probe on face ${key.plane} of placement ${key.placement} again, then record.`
    : `Seat the probe in hole ${key.hole} of placement ${key.placement} again, then record.`, "");
  (state.source.reads ? $("record-source") : $("reading")).focus();
}

async function finish() {
  try {
    await api("api/finish", {});
    setMessage("Identifying the robot\u2026", "");
  } catch (e) {
    setMessage(`Cannot finish: ${e.message}`, "warn");
  }
  await refresh();
  schedule();
}

function schedule() {
  clearTimeout(pollTimer);
  const running = state && state.calibration.status === "running";
  pollTimer = setTimeout(async () => { if (!busy) await refresh(); schedule(); }, running ? 700 : 3000);
}

document.addEventListener("DOMContentLoaded", () => {
  $("reading-form").addEventListener("submit", (event) => {
    event.preventDefault();
    const key = touchBody();
    if (!key) return;
    post({ ...key, text: $("reading").value }, $("reading"));
  });
  $("record-source").addEventListener("click", () => {
    const key = touchBody();  // the touch shown is the touch recorded
    if (key) post(key, $("record-source"));
  });
  $("back-to-next").addEventListener("click", () => {
    target = null;
    render();
    setMessage("", "");
    (state.source.reads ? $("record-source") : $("reading")).focus();
  });
  $("finish").addEventListener("click", finish);
  refresh().then(() => {
    const first = state && state.source.reads ? $("record-source") : $("reading");
    if (first && !first.disabled) first.focus();
    schedule();
  });
});
