// Fit tab: one image fitted (POST /v1/fit), and everything the fit says about it: the template
// over the image, the re-render beside the input, category with its runners-up, pose, shape,
// confidence with a plain reading, the paint swatch and the fit JSON to copy. Uses app.js's and
// advice.js's helpers.
"use strict";

function runnersUp(fit) {
  // model_scores: per template, the fitted cost (lower is better; the chosen model has the lowest).
  return Object.entries(fit.model_scores || {}).filter(([, v]) => typeof v === "number").sort((a, b) => a[1] - b[1]);
}

async function onFit(ev) {
  ev.preventDefault();
  const form = ev.target;
  const f = await postForm(form, "/v1/fit", $("#fit-button"), "Fitting…",
    "Fitting the image: finding the vehicle, its template, pose, paint and light…");
  if (!f) return;
  const hadBox = boxGiven(form, "bbox");
  $("#fit-result").hidden = false;
  $("#fit-input").src = $("#fit-image-preview").src;
  $("#fit-overlay").src = f.previews.overlay;
  $("#fit-rerendered").src = f.previews.rerendered;
  $("#fit-category").innerHTML = `<b>${esc(f.category || f.model)}</b> (template ${esc(f.model)})`;
  const runners = $("#fit-runners");
  runners.replaceChildren();
  for (const [model, score] of runnersUp(f)) {
    const li = document.createElement("li");
    li.dataset.model = model;
    li.textContent = `${model}: ${score.toFixed(2)}${model === f.model ? " (chosen)" : ""}`;
    runners.appendChild(li);
  }
  const p = f.pose;
  $("#fit-pose").textContent = `azimuth ${azimuth(p.azimuth_deg)}° (0 = front, 90 = left side, 180 = rear), ` +
    `elevation ${p.elevation_deg.toFixed(0)}°, distance ${p.distance_m.toFixed(1)} m`;
  const dims = f.shape && f.shape.dimensions_m ? f.shape.dimensions_m.map((v) => v.toFixed(2)).join(" × ") : null;
  $("#fit-shape").textContent = dims ? `${dims} m (length × width × height)` +
    (f.shape.params && Math.abs(f.shape.params.height_scale - 1) > 1e-6 ? `, ${f.shape.params.height_scale.toFixed(2)}× the template's height` : "")
    : "the template as it is";
  const conf = typeof f.confidence === "number" ? f.confidence : null;
  $("#fit-confidence").innerHTML = conf === null ? "not known"
    : `${Math.round(100 * conf)} %: ${esc(confidenceReading(conf, fitFloor(f)))}.${fitWarning("this", f, hadBox)}`;
  $("#fit-paint").innerHTML = `${paintSwatch(f)} <span class="muted">${f.paint ? "— the body as photographed " +
    "(its sunlit side), white-balanced; CIELAB " + f.paint.lab.map((v) => (v === null ? "–" : v.toFixed(0))).join(", ")
    : ""}${f.candidates && f.candidates.length > 1
    ? `; ${f.candidates.length - 1} other vehicle(s) seen: draw a box to fit another` : ""}</span>`;
  $("#fit-json").textContent = JSON.stringify(Object.fromEntries(Object.entries(f).filter(([k]) => k !== "previews")), null, 1);
  setStatus(`Fitted: ${f.category || f.model}, azimuth ${azimuth(p.azimuth_deg)}°, confidence ` +
    `${conf === null ? "n/a" : Math.round(100 * conf) + " %"}.`, "ok");
}

async function copyFitJson() {
  const text = $("#fit-json").textContent;
  try {
    await navigator.clipboard.writeText(text);
    setStatus("Copied the fit JSON.", "ok");
  } catch (e) {
    const range = document.createRange(); // no clipboard permission: select it for Ctrl+C
    range.selectNodeContents($("#fit-json"));
    getSelection().removeAllRanges();
    getSelection().addRange(range);
    setStatus("Selected the fit JSON: press Ctrl+C to copy it.", "ok");
  }
}

document.addEventListener("DOMContentLoaded", () => $("#fit-copy").addEventListener("click", (e) => { e.preventDefault(); copyFitJson(); }));
