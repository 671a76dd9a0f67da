// Advice from state: what the viewer says about a fit, from the calibration in force and from
// what the user gave (a box or not); the parts table and its heat-map legend. Uses app.js's
// $, api, esc, fmtNmd, swatch.
"use strict";

// ---------------------------------------------------------------- the calibrated confidence floor

// A fit of confidence c counts for w = c^gamma of its NMD (engine/decision/calibration.py):
// p_same = w * p_nmd + (1 - w) * prior, so even a perfect NMD with a sure partner gives at most
// prior + w * (1 - prior). Below c_floor = ((same_at - prior) / (1 - prior))^(1 / gamma) no
// comparison with this fit can reach "same": the viewer warns from there, whatever the path
// (a box or none). Packaged visible calibration: same_at 0.9, prior 0.5, gamma 1 -> 0.80.
const FIT_FLOOR = {}; // spectrum -> floor
const FIT_FLOOR_DEFAULT = 0.8;

function floorOf(cal, method = "full") {
  const m = (cal.methods && (cal.methods[method] || cal.methods.full)) || {};
  const same = cal.thresholds ? cal.thresholds.same : 0.9;
  const prior = typeof m.prior === "number" ? m.prior : 0.5;
  const gamma = typeof m.gamma === "number" && m.gamma > 0 ? m.gamma : 1;
  if (same <= prior) return 0;
  return Math.min(1, Math.pow((same - prior) / (1 - prior), 1 / gamma));
}

async function confidenceFloor(spectrum) {
  if (!(spectrum in FIT_FLOOR)) {
    try {
      FIT_FLOOR[spectrum] = floorOf((await api("GET", `/v1/calibrations/${spectrum}`)).data.calibration);
    } catch (e) {
      return FIT_FLOOR_DEFAULT; // the calibration could not be read: the packaged value
    }
  }
  return FIT_FLOOR[spectrum];
}

function fitFloor(fit) {
  return FIT_FLOOR[fit.spectrum || "visible"] ?? FIT_FLOOR_DEFAULT;
}

// Post `form` to `url` with `button` busy, the seconds elapsed ticking in the status line beside
// how long the last such request took (kept in localStorage), and the server's stage with its
// estimate in the form's .stage-box (static/progress.js); the answer's data (null on an error,
// already shown), with the calibrated floor of the form's spectrum loaded.
async function postForm(form, url, button, label, waiting) {
  const fd = new FormData(form);
  const key = `vmatch-took-${url}`;
  const last = Number(localStorage.getItem(key)) || 0;
  const t0 = Date.now();
  const tick = () => setStatus(`${waiting} ${Math.round((Date.now() - t0) / 1000)} s elapsed` +
    (last ? ` (the last one took ${Math.round(last)} s; a busy server takes longer).` : " (usually 5-80 s)."));
  tick();
  const timer = setInterval(tick, 1000);
  const pid = newProgressId();
  const box = form.querySelector(".stage-box");
  const follow = box ? followProgress(pid, box) : null;
  let res;
  try {
    res = await busy(button, label, () => api("POST", url, fd, { "X-Progress-Id": pid }));
  } finally {
    clearInterval(timer);
    if (follow) follow.stop();
  }
  if (!res) return null;
  localStorage.setItem(key, String((Date.now() - t0) / 1000));
  await confidenceFloor(fd.get("spectrum") || "visible");
  return res.data;
}

// A box typed or drawn in the form field `name` of `form`.
function boxGiven(form, name) {
  const el = form && form.querySelector(`[name=${name}]`);
  return !!(el && el.value.trim());
}

// ---------------------------------------------------------------- the paint swatch

// CIELAB (D65) -> sRGB 0-255, the inverse of engine/photometry/paint.py's srgb_to_lab.
function labToRgb([L, a, b]) {
  const fy = (L + 16) / 116, fx = fy + a / 500, fz = fy - b / 200;
  const inv = (t) => (t > 6 / 29 ? t ** 3 : 3 * (6 / 29) ** 2 * (t - 4 / 29));
  const [X, Y, Z] = [0.95047 * inv(fx), inv(fy), 1.08883 * inv(fz)];
  const lin = [3.2404542 * X - 1.5371385 * Y - 0.4985314 * Z, -0.969266 * X + 1.8760108 * Y + 0.041556 * Z,
    0.0556434 * X - 0.2040259 * Y + 1.0572252 * Z];
  return lin.map((c) => {
    const v = Math.max(0, Math.min(1, c));
    return Math.round(255 * (v <= 0.0031308 ? 12.92 * v : 1.055 * v ** (1 / 2.4) - 0.055));
  });
}

// The fit's paint as a swatch with its name (the contract's {lab, name}); an older fit without
// one: its albedo, which says little about the colour seen.
function paintSwatch(fit) {
  const p = fit.paint;
  if (p && p.lab && p.lab.every((v) => typeof v === "number")) {
    const rgb = labToRgb(p.lab);
    return `<span class="swatch" data-rgb="${rgb.join(",")}" title="L* ${p.lab[0].toFixed(0)}, a* ${p.lab[1].toFixed(0)}, ` +
      `b* ${p.lab[2].toFixed(0)}" style="background: rgb(${rgb.join(",")})"></span> ${esc(p.name || "")}`;
  }
  return `${swatch(fit.albedo)} (albedo)`;
}

// ---------------------------------------------------------------- one fit in words

// A plain reading of a calibrated confidence: about c of such fits have the azimuth within 20°.
function confidenceReading(conf, floor) {
  if (conf === null || conf === undefined) return "";
  const pct = Math.round(100 * conf);
  if (conf >= 0.999) return "the pose was given";
  if (conf >= floor) return `trustworthy: about ${pct} in 100 such fits have the right view`;
  if (conf >= 0.5) return `doubtful: only about ${pct} in 100 such fits have the right view`;
  return `probably wrong: only about ${pct} in 100 such fits have the right view`;
}

// The warning under a fit below the calibrated floor: it asks for a box only when none was given.
function fitWarning(title, fit, hadBox) {
  const conf = typeof fit.confidence === "number" ? fit.confidence : null;
  const floor = fitFloor(fit);
  if (conf === null || conf >= floor) return "";
  const what = `Uncertain fit (confidence ${Math.round(100 * conf)} %, below the ${Math.round(100 * floor)} % a ` +
    "“same” answer needs)";
  const ask = hadBox
    ? "the box was given, so the template or view may not fit this vehicle: check the overlay, or tighten the box."
    : `draw the vehicle's box on the ${esc(title.toLowerCase())} image and try again.`;
  return ` <span class="unsure">${what}: ${ask}</span>`;
}

function azimuth(deg) {
  return ((Math.round(deg) % 360) + 360) % 360; // 359.6 reads 0°, never 360°
}

function fitSummary(title, fit, hadBox = false) {
  const p = fit.pose;
  const conf = typeof fit.confidence === "number" ? fit.confidence : null;
  const sure = conf === null ? "" : `, confidence ${Math.round(100 * conf)} %`;
  // Without a box the search reports every vehicle it saw (the fitted one first).
  const others = (fit.candidates || []).slice(1);
  const seen = others.length
    ? ` <span class="candidates">Also seen: ${others.map((c) => `${esc(c.model)} at ${c.bbox.map((v) => Math.round(v)).join(",")}`).join("; ")}` +
      ` (draw its box to fit another one).</span>`
    : "";
  // The adapted shape: the template stretched in height when that fitted better.
  const h = fit.shape && fit.shape.params ? fit.shape.params.height_scale : 1;
  const dims = fit.shape && fit.shape.dimensions_m ? fit.shape.dimensions_m.map((v) => v.toFixed(2)).join(" × ") : "";
  const shape = h && Math.abs(h - 1) > 1e-6
    ? ` <span class="shape">(${h.toFixed(1)}× its height: ${dims} m)</span>` : "";
  return `<b>${title}</b>: model <b>${esc(fit.model)}</b>${shape}, azimuth ${azimuth(p.azimuth_deg)}°, ` +
    `elevation ${p.elevation_deg.toFixed(0)}°, ${p.distance_m.toFixed(1)} m, ${endSeen(fit)}paint ${paintSwatch(fit)} ` +
    `(fit ${fit.timings_ms.total.toFixed(0)} ms${sure})${fitWarning(title, fit, hadBox)}${seen}`;
}

// Which end the camera sees (the contract's front_rear: p = the calibrated chance the fit is not
// turned round). Below TURN_DOUBT the page says so instead of drawing one end as certain.
const TURN_DOUBT = 0.8;
function endSeen(fit) {
  const fr = fit.front_rear;
  if (!fr || !fr.view || typeof fr.p !== "number") return "";
  const end = fr.view === "side" ? "the side" : `the ${fr.view}`;
  if (fr.p < TURN_DOUBT) {
    const other = fr.view === "side" ? "facing the other way" : "turned round";
    return `<span class="unsure turn-doubt">sees ${end}, but could be ${other} (p ${fr.p.toFixed(2)} that it is not)</span>, `;
  }
  return `sees ${end} (p ${fr.p.toFixed(2)}), `;
}

// Under the relit preview: the grey checker is the target's vehicle where the reference shows
// nothing; a fit below the floor makes the whole picture doubtful, and the note says so.
function relitNote(m) {
  const doubtful = [["reference", m.reference], ["target", m.target]]
    .filter(([, f]) => typeof f.confidence === "number" && f.confidence < fitFloor(f)).map(([w]) => w);
  const checker = "Grey checker: parts of the target the reference image does not show (not compared).";
  return doubtful.length
    ? `<span class="unsure">The ${doubtful.join(" and ")} fit is uncertain: this picture may not show the car as it is.</span> ${checker}`
    : checker;
}

// ---------------------------------------------------------------- parts table and legend

const PART_LABEL = { body: "body", roof: "roof", bonnet_boot: "bonnet / boot", sides: "sides",
  ends: "front and rear", glass_wheels_lights: "glass, wheels, lights" };
// The disjoint parts (body is the union of the first four: it is no row of its own).
const LEAF_PARTS = ["roof", "bonnet_boot", "sides", "ends", "glass_wheels_lights"];
// engine/decision/residuals.py: blue (0) - yellow (HEAT_MAX / 2) - red (HEAT_MAX and above).
const HEAT_MAX = 0.4;
const HEAT_STOPS = [[0.15, 0.35, 0.9], [0.95, 0.85, 0.15], [0.9, 0.1, 0.1]];

function heatRGB(value) {
  const x = Math.max(0, Math.min(1, value / HEAT_MAX));
  const [lo, hi, t] = x <= 0.5 ? [HEAT_STOPS[0], HEAT_STOPS[1], x / 0.5] : [HEAT_STOPS[1], HEAT_STOPS[2], (x - 0.5) / 0.5];
  return lo.map((v, k) => Math.round(255 * (v + t * (hi[k] - v))));
}

// Percentages that add up to exactly 100 (largest remainders), from non-negative weights.
function percentages(weights) {
  const total = weights.reduce((a, b) => a + b, 0);
  if (!(total > 0)) return weights.map(() => 0);
  const raw = weights.map((w) => (100 * w) / total);
  const out = raw.map(Math.floor);
  const order = raw.map((r, i) => [r - out[i], i]).sort((a, b) => b[0] - a[0]);
  for (let k = 0; k < 100 - out.reduce((a, b) => a + b, 0); k++) out[order[k % order.length][1]] += 1;
  return out;
}

// The parts of one comparison: each disjoint part's value (its NMD if the whole vehicle differed
// so) and its share of the squared difference (pixels x value², to 100 %), with the colour the
// heat map draws it in; the caption gives the combined value of these same rows.
function showParts(table, residuals) {
  const body = $("tbody", table);
  body.replaceChildren();
  const caption = table.querySelector("caption") || table.insertBefore(document.createElement("caption"), table.firstChild);
  if (!residuals) { table.hidden = true; return; }
  table.hidden = false;
  const rows = LEAF_PARTS.filter((k) => residuals.regions[k]).map((k) => [k, residuals.regions[k]]);
  const scored = rows.filter(([, r]) => typeof r.value === "number");
  const weights = scored.map(([, r]) => r.pixels * r.value * r.value);
  const pcts = percentages(weights);
  const pixels = scored.reduce((a, [, r]) => a + r.pixels, 0);
  const combined = pixels ? Math.sqrt(weights.reduce((a, b) => a + b, 0) / pixels) : null;
  caption.textContent = `Where they differ, part by part (${fmtNmd(combined)} over these parts, the texture term of ` +
    "the comparison drawn in the heat map); shares add up to 100 %.";
  for (const [name, r] of rows) {
    const tr = document.createElement("tr");
    tr.dataset.part = name;
    if (name === residuals.most_different) tr.classList.add("worst");
    const i = scored.findIndex(([k]) => k === name);
    const chip = i >= 0 ? `<span class="chip" style="background: rgb(${heatRGB(r.value).join(",")})"></span>` : "";
    tr.innerHTML = `<td></td><td class="num">${chip}${i >= 0 ? fmtNmd(r.value) : "too few pixels"}</td>` +
      `<td class="num share">${i >= 0 ? `${pcts[i]} %` : "–"}</td>`;
    tr.firstElementChild.textContent = PART_LABEL[name] || name;
    body.appendChild(tr);
  }
}
