//! `trace --html`: one self-contained HTML file that plays a recorded episode back in a browser:
//! play, pause and step through the slots; UAV paths, coverage footprints and the slot's
//! associations on a map of the area; batteries; the running KPIs; every user's accumulated
//! throughput. No network, no external script: the page is the template below with the episode
//! embedded as JSON.
//!
//! Data flow: [`Trace`] -> [`ViewerData`] (only what the page draws; field names as in the
//! JSON-lines trace, so the two can be compared) -> JSON, with `<` escaped as `\u003c` so that no
//! string can close the `<script>` element that holds it -> the page's script parses it with
//! `JSON.parse` and draws slot by slot on two canvases.
//!
//! The page also answers two URL fragments, for tests and for sharing a moment of an episode:
//! `#slot=N` opens at slot N (0-based), and `#selftest` draws every slot once and writes
//! `selftest ok: N slots, composite X` (or the error) into the element `#selftest`, which a
//! headless browser's `--dump-dom` prints.

use std::path::Path;

use serde::Serialize;

use crate::env::kpi::Kpis;
use crate::env::trace::Trace;
use crate::env::Zone;

use super::CliError;

/// Everything the page draws, built from a [`Trace`].
#[derive(Debug, Serialize)]
pub struct ViewerData<'a> {
    /// The policy's name.
    pub policy: &'a str,
    /// The episode seed.
    pub seed: u64,
    /// Side L of the square area, m.
    pub area_side_m: f64,
    /// Radius of a UAV's coverage footprint on the ground, m: sqrt(R_cov^2 - h^2).
    pub footprint_m: f64,
    /// Charging radius R_cg around each station, m.
    pub charging_radius_m: f64,
    /// Battery capacity E_max, J.
    pub battery_capacity_j: f64,
    /// User positions (x, y), m.
    pub users: &'a [[f64; 2]],
    /// Station positions (x, y), m.
    pub stations: &'a [[f64; 2]],
    /// The no-fly zones, drawn grey (left out when there are none).
    #[serde(skip_serializing_if = "<[Zone]>::is_empty")]
    pub no_fly_zones: &'a [Zone],
    /// UAV start positions (x, y), m.
    pub uav_start: &'a [[f64; 2]],
    /// One entry per slot.
    pub slots: Vec<ViewerSlot<'a>>,
}

/// One slot as the page draws it.
#[derive(Debug, Serialize)]
pub struct ViewerSlot<'a> {
    /// UAV positions after the movement phase, m.
    pub uav_positions: &'a [[f64; 2]],
    /// UAV speeds during the movement phase, m/s.
    pub speeds_mps: &'a [f64],
    /// UAV batteries after the slot, J.
    pub energies_j: &'a [f64],
    /// Whether each UAV charged in the slot.
    pub charging: &'a [bool],
    /// Whether each UAV is grounded.
    pub grounded: &'a [bool],
    /// The slot's associations as (UAV, user) pairs; the page draws one line per pair.
    pub links: Vec<[usize; 2]>,
    /// Accumulated throughput per user after the slot, bit.
    pub throughput_bits: &'a [f64],
    /// The slot's reward.
    pub reward: f64,
    /// The running KPIs after the slot.
    pub kpis: Kpis,
}

impl<'a> ViewerData<'a> {
    /// What the page needs of `trace`.
    pub fn of(trace: &'a Trace) -> Self {
        let h = &trace.header;
        let c = &h.config;
        Self {
            policy: &h.policy,
            seed: h.seed,
            area_side_m: c.area_side_m,
            footprint_m: c.footprint_sq_m2().sqrt(),
            charging_radius_m: c.charging_radius_m,
            battery_capacity_j: c.battery_capacity_j,
            users: &h.users,
            stations: &h.stations,
            no_fly_zones: &c.no_fly_zones,
            uav_start: &h.uav_start,
            slots: trace
                .slots
                .iter()
                .map(|s| ViewerSlot {
                    uav_positions: &s.uav_positions,
                    speeds_mps: &s.speeds_mps,
                    energies_j: &s.energies_j,
                    charging: &s.charging,
                    grounded: &s.grounded,
                    links: s.links.iter().map(|l| [l.uav, l.user]).collect(),
                    throughput_bits: &s.throughput_bits,
                    reward: s.reward,
                    kpis: s.kpis,
                })
                .collect(),
        }
    }
}

/// The id of the `<script type="application/json">` element that holds the episode.
pub const DATA_ELEMENT_ID: &str = "trace-data";

/// The page for `trace`.
pub fn html(trace: &Trace) -> Result<String, CliError> {
    let json = serde_json::to_string(&ViewerData::of(trace)).map_err(CliError::Json)?;
    // In JSON `<` can only occur inside a string, where `\u003c` means the same character, so
    // this keeps the JSON equal while no `</script>` can end the element early.
    let json = json.replace('<', "\\u003c");
    let title = format!("mmdegat trace: {} seed {}", trace.header.policy, trace.header.seed)
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;");
    Ok(TEMPLATE.replace("{{TITLE}}", &title).replace("{{DATA_ID}}", DATA_ELEMENT_ID).replace("{{DATA}}", &json))
}

/// Writes the page for `trace` to `path`.
pub fn write_html(trace: &Trace, path: &Path) -> Result<(), CliError> {
    let page = html(trace)?;
    std::fs::write(path, page).map_err(|source| CliError::Io { path: path.display().to_string(), source })
}

/// The page. `{{TITLE}}`, `{{DATA_ID}}` and `{{DATA}}` are filled in by [`html`]; the data goes
/// last so that the script finds it parsed.
const TEMPLATE: &str = r##"<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{{TITLE}}</title>
<style>
  body { font: 14px sans-serif; margin: 16px; color: #222; }
  h1 { font-size: 18px; margin: 0 0 8px 0; }
  h2 { font-size: 15px; margin: 12px 0 4px 0; }
  #controls { margin: 8px 0; display: flex; gap: 8px; align-items: center; flex-wrap: wrap; }
  #controls input[type=range] { width: 360px; }
  #main { display: flex; gap: 16px; align-items: flex-start; }
  canvas { border: 1px solid #999; background: #fff; }
  table { border-collapse: collapse; }
  td, th { padding: 2px 8px; text-align: left; }
  td.num { text-align: right; font-variant-numeric: tabular-nums; }
  .bar { display: inline-block; width: 120px; height: 10px; border: 1px solid #666; vertical-align: middle; }
  .fill { height: 100%; }
  .swatch { display: inline-block; width: 12px; height: 12px; vertical-align: middle; }
  #legend div { margin: 2px 0; }
  #selftest { color: #666; }
</style>
</head>
<body>
<h1 id="title">{{TITLE}}</h1>
<div id="controls">
  <button id="play" title="space">play</button>
  <button id="prev" title="left arrow">&#9664; step</button>
  <button id="next" title="right arrow">step &#9654;</button>
  <input id="slider" type="range" min="0" value="0">
  <span id="slot-label"></span>
  <label>slots per second <select id="speed">
    <option>2</option><option selected>10</option><option>30</option><option>100</option>
  </select></label>
</div>
<div id="main">
  <canvas id="map" width="640" height="640"></canvas>
  <div>
    <h2>Running KPIs after the slot</h2>
    <table id="kpis"></table>
    <h2>UAVs</h2>
    <table id="uavs"></table>
    <h2>Legend</h2>
    <div id="legend">
      <div>&#9650; station, dashed circle: charging range R<sub>cg</sub></div>
      <div>dots: users, grey (nothing yet) to dark red (most accumulated throughput)</div>
      <div>coloured line: a UAV's path so far; circle: its coverage footprint; thin lines: its
        associations in this slot</div>
      <div>UAV marker: filled flying, ring charging, cross grounded</div>
    </div>
  </div>
</div>
<h2>Accumulated throughput per user (bar height: share of the episode's largest; colour: the UAV serving it in this slot)</h2>
<canvas id="users" width="960" height="160"></canvas>
<pre id="selftest"></pre>
<script type="application/json" id="{{DATA_ID}}">{{DATA}}</script>
<script>
"use strict";
const D = JSON.parse(document.getElementById("{{DATA_ID}}").textContent);
const N_SLOTS = D.slots.length;
const K = D.uav_start.length;
const COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf"];
const colour = (k) => COLOURS[k % COLOURS.length];
const map = document.getElementById("map");
const mctx = map.getContext("2d");
const bars = document.getElementById("users");
const bctx = bars.getContext("2d");
const slider = document.getElementById("slider");
slider.max = Math.max(N_SLOTS - 1, 0);
// The largest accumulated throughput of the episode fixes the scale of colours and bars, so
// that they grow as the episode goes on.
let maxTheta = 0;
for (const s of D.slots) for (const t of s.throughput_bits) maxTheta = Math.max(maxTheta, t);

// Area coordinates (m, y up) to canvas pixels (y down).
const px = (x) => (x / D.area_side_m) * map.width;
const py = (y) => map.height - (y / D.area_side_m) * map.height;
const pr = (r) => (r / D.area_side_m) * map.width;

function heat(frac) {
  const f = Math.min(Math.max(frac, 0), 1);
  const mix = (a, b) => Math.round(a + (b - a) * f);
  return "rgb(" + mix(200, 165) + "," + mix(200, 0) + "," + mix(200, 38) + ")";
}

function drawMap(t) {
  const s = D.slots[t];
  mctx.clearRect(0, 0, map.width, map.height);
  mctx.lineWidth = 1;
  mctx.fillStyle = "rgba(90, 90, 90, 0.45)";
  for (const z of D.no_fly_zones || []) {
    mctx.beginPath();
    if (z.rect) {
      mctx.rect(px(z.rect.min[0]), py(z.rect.max[1]), pr(z.rect.max[0] - z.rect.min[0]), pr(z.rect.max[1] - z.rect.min[1]));
    } else if (z.circle) {
      mctx.arc(px(z.circle.centre[0]), py(z.circle.centre[1]), pr(z.circle.radius), 0, 2 * Math.PI);
    }
    mctx.fill();
  }
  for (const st of D.stations) {
    mctx.setLineDash([4, 4]);
    mctx.strokeStyle = "#555";
    mctx.beginPath();
    mctx.arc(px(st[0]), py(st[1]), pr(D.charging_radius_m), 0, 2 * Math.PI);
    mctx.stroke();
    mctx.setLineDash([]);
    mctx.fillStyle = "#000";
    mctx.beginPath();
    mctx.moveTo(px(st[0]), py(st[1]) - 8);
    mctx.lineTo(px(st[0]) - 7, py(st[1]) + 5);
    mctx.lineTo(px(st[0]) + 7, py(st[1]) + 5);
    mctx.closePath();
    mctx.fill();
  }
  mctx.globalAlpha = 0.35;
  for (const [k, j] of s.links) {
    const q = s.uav_positions[k];
    const u = D.users[j];
    mctx.strokeStyle = colour(k);
    mctx.beginPath();
    mctx.moveTo(px(q[0]), py(q[1]));
    mctx.lineTo(px(u[0]), py(u[1]));
    mctx.stroke();
  }
  mctx.globalAlpha = 1;
  D.users.forEach((u, j) => {
    mctx.fillStyle = heat(maxTheta > 0 ? s.throughput_bits[j] / maxTheta : 0);
    mctx.beginPath();
    mctx.arc(px(u[0]), py(u[1]), 3.5, 0, 2 * Math.PI);
    mctx.fill();
  });
  for (let k = 0; k < K; k++) {
    mctx.strokeStyle = colour(k);
    mctx.lineWidth = 1.5;
    mctx.beginPath();
    mctx.moveTo(px(D.uav_start[k][0]), py(D.uav_start[k][1]));
    for (let i = 0; i <= t; i++) mctx.lineTo(px(D.slots[i].uav_positions[k][0]), py(D.slots[i].uav_positions[k][1]));
    mctx.stroke();
    const q = s.uav_positions[k];
    mctx.lineWidth = 1;
    mctx.globalAlpha = 0.5;
    mctx.beginPath();
    mctx.arc(px(q[0]), py(q[1]), pr(D.footprint_m), 0, 2 * Math.PI);
    mctx.stroke();
    mctx.globalAlpha = 1;
    mctx.lineWidth = 2.5;
    mctx.beginPath();
    if (s.grounded[k]) {
      mctx.moveTo(px(q[0]) - 7, py(q[1]) - 7);
      mctx.lineTo(px(q[0]) + 7, py(q[1]) + 7);
      mctx.moveTo(px(q[0]) + 7, py(q[1]) - 7);
      mctx.lineTo(px(q[0]) - 7, py(q[1]) + 7);
      mctx.stroke();
    } else {
      mctx.arc(px(q[0]), py(q[1]), 7, 0, 2 * Math.PI);
      mctx.fillStyle = colour(k);
      if (s.charging[k]) mctx.stroke(); else mctx.fill();
    }
    mctx.lineWidth = 1;
  }
}

function drawBars(t) {
  const s = D.slots[t];
  const n = D.users.length;
  bctx.clearRect(0, 0, bars.width, bars.height);
  const servedBy = new Array(n).fill(-1);
  for (const [k, j] of s.links) servedBy[j] = k;
  const w = bars.width / Math.max(n, 1);
  for (let j = 0; j < n; j++) {
    const h = maxTheta > 0 ? (s.throughput_bits[j] / maxTheta) * (bars.height - 4) : 0;
    bctx.fillStyle = servedBy[j] >= 0 ? colour(servedBy[j]) : "#aaa";
    bctx.fillRect(j * w + 0.5, bars.height - h, Math.max(w - 1, 1), h);
  }
}

function cell(text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  return td;
}

function drawTables(t) {
  const s = D.slots[t];
  const kpis = document.getElementById("kpis");
  kpis.replaceChildren();
  for (const [name, v] of [
    ["fairness (Jain)", s.kpis.fairness.toFixed(4)],
    ["efficiency, bit/J", s.kpis.efficiency_bit_per_j.toFixed(1)],
    ["efficiency (normalised)", s.kpis.efficiency_norm.toFixed(4)],
    ["composite", s.kpis.composite.toFixed(4)],
    ["slot reward", s.reward.toFixed(4)],
  ]) {
    const tr = document.createElement("tr");
    tr.append(cell(name), cell(v, "num"));
    kpis.append(tr);
  }
  const uavs = document.getElementById("uavs");
  uavs.replaceChildren();
  const head = document.createElement("tr");
  for (const h of ["UAV", "battery", "", "speed, m/s", "state", "users served"]) {
    const th = document.createElement("th");
    th.textContent = h;
    head.append(th);
  }
  uavs.append(head);
  for (let k = 0; k < K; k++) {
    const tr = document.createElement("tr");
    const id = cell("");
    const sw = document.createElement("span");
    sw.className = "swatch";
    sw.style.background = colour(k);
    id.append(sw, " " + k);
    const frac = s.energies_j[k] / D.battery_capacity_j;
    const bar = cell("");
    const outer = document.createElement("span");
    outer.className = "bar";
    const fill = document.createElement("div");
    fill.className = "fill";
    fill.style.width = (100 * Math.min(Math.max(frac, 0), 1)).toFixed(1) + "%";
    fill.style.background = frac < 0.3 ? "#d62728" : "#2ca02c";
    outer.append(fill);
    bar.append(outer);
    const state = s.grounded[k] ? "grounded" : s.charging[k] ? "charging" : "flying";
    const served = s.links.filter(([u]) => u === k).length;
    tr.append(id, bar, cell((100 * frac).toFixed(0) + " %", "num"), cell(s.speeds_mps[k].toFixed(1), "num"),
      cell(state), cell(String(served), "num"));
    uavs.append(tr);
  }
}

let slot = 0;
function show(t) {
  if (N_SLOTS === 0) {
    document.getElementById("slot-label").textContent = "no slots";
    return;
  }
  slot = Math.min(Math.max(t, 0), N_SLOTS - 1);
  slider.value = slot;
  document.getElementById("slot-label").textContent = "slot " + (slot + 1) + " of " + N_SLOTS;
  drawMap(slot);
  drawBars(slot);
  drawTables(slot);
}

let timer = null;
const playButton = document.getElementById("play");
function pause() {
  clearInterval(timer);
  timer = null;
  playButton.textContent = "play";
}
function play() {
  if (slot >= N_SLOTS - 1) show(0);
  playButton.textContent = "pause";
  const rate = Number(document.getElementById("speed").value);
  timer = setInterval(() => {
    if (slot >= N_SLOTS - 1) pause(); else show(slot + 1);
  }, 1000 / rate);
}
playButton.onclick = () => (timer ? pause() : play());
document.getElementById("prev").onclick = () => { pause(); show(slot - 1); };
document.getElementById("next").onclick = () => { pause(); show(slot + 1); };
document.getElementById("speed").onchange = () => { if (timer) { pause(); play(); } };
slider.oninput = () => { pause(); show(Number(slider.value)); };
document.addEventListener("keydown", (e) => {
  if (e.key === " ") { e.preventDefault(); playButton.onclick(); }
  if (e.key === "ArrowLeft") document.getElementById("prev").onclick();
  if (e.key === "ArrowRight") document.getElementById("next").onclick();
});

const hash = window.location.hash;
if (hash === "#selftest") {
  const out = document.getElementById("selftest");
  try {
    for (let t = 0; t < N_SLOTS; t++) show(t);
    const last = N_SLOTS > 0 ? D.slots[N_SLOTS - 1].kpis.composite.toFixed(4) : "none";
    out.textContent = "selftest ok: " + N_SLOTS + " slots, composite " + last;
  } catch (e) {
    out.textContent = "selftest failed: " + e;
  }
} else {
  const m = /^#slot=(\d+)$/.exec(hash);
  show(m ? Number(m[1]) : 0);
}
</script>
</body>
</html>
"##;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::policy::Greedy;
    use crate::env::trace::record_episode;
    use crate::env::ScenarioConfig;

    /// The JSON between the data element's tags.
    fn embedded(page: &str) -> serde_json::Value {
        let open = format!("<script type=\"application/json\" id=\"{DATA_ELEMENT_ID}\">");
        let start = page.find(&open).expect("data element") + open.len();
        let end = start + page[start..].find("</script>").expect("end of data element");
        serde_json::from_str(&page[start..end]).expect("embedded JSON parses")
    }

    #[test]
    fn a_name_with_markup_cannot_end_the_data_element_and_round_trips() {
        let config = ScenarioConfig { num_uavs: 2, num_users: 6, episode_slots: 3, ..ScenarioConfig::default() };
        let mut trace = record_episode(config, &mut Greedy::new(), 4, 3).unwrap();
        trace.header.policy = "a</script><b>&".to_owned();
        let page = html(&trace).unwrap();
        // The page's own two scripts end, nothing else does.
        assert_eq!(page.matches("</script>").count(), 2);
        let data = embedded(&page);
        assert_eq!(data["policy"], "a</script><b>&");
        assert_eq!(data["slots"].as_array().unwrap().len(), 3);
        assert!(page.contains("<title>mmdegat trace: a&lt;/script&gt;&lt;b&gt;&amp; seed 4</title>"));
    }
}
