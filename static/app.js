// vmatch viewer: match two uploads, manage galleries, recognize a probe.
// Plain JavaScript talking only to this server's /v1 API.
"use strict";

const NMD_MAX = Math.SQRT2; // NMD of two images with nothing in common

const $ = (sel, root = document) => root.querySelector(sel);

// ---------------------------------------------------------------- API helpers

function apiKeyHeaders() {
  const key = $("#api-key").value.trim();
  return key ? { "X-API-Key": key } : {};
}

async function api(method, url, body, headers = {}) {
  const opts = { method, headers: { ...apiKeyHeaders(), ...headers } };
  if (body instanceof FormData) {
    opts.body = body;
  } else if (body !== undefined) {
    opts.body = JSON.stringify(body);
    opts.headers["Content-Type"] = "application/json";
  }
  const r = await fetch(url, opts);
  if (r.status === 204) return null;
  let data = null;
  try { data = await r.json(); } catch (e) { /* not JSON */ }
  if (!r.ok) {
    const detail = data && typeof data.detail === "string" ? data.detail : `The server answered ${r.status}.`;
    throw new Error(detail);
  }
  return { status: r.status, data };
}

function setStatus(text, kind = "") {
  const el = $("#status");
  el.textContent = text;
  el.className = "status " + kind;
}

async function busy(button, label, work) {
  const old = button.textContent;
  button.disabled = true;
  button.textContent = label;
  try {
    return await work();
  } catch (e) {
    setStatus(e.message, "error");
    return undefined;
  } finally {
    button.disabled = false;
    button.textContent = old;
  }
}

// ---------------------------------------------------------------- small views

function fmtNmd(x) {
  return x === null || x === undefined ? "n/a" : x.toFixed(3);
}

function paintBar(el, nmd) {
  const frac = nmd === null || nmd === undefined ? 1 : Math.min(1, nmd / NMD_MAX);
  el.style.width = `${Math.max(3, 100 * frac).toFixed(1)}%`;
  el.className = "bar-fill" + (frac > 0.5 ? " far" : frac > 0.25 ? " mid" : "");
}

function swatch(albedo) {
  const a = albedo.map((v) => Math.round(255 * Math.max(0, Math.min(1, v / Math.max(1, ...albedo)))));
  const rgb = a.length === 1 ? [a[0], a[0], a[0]] : a;
  return `<span class="swatch" style="background: rgb(${rgb.join(",")})"></span>`;
}

function esc(text) {
  return String(text).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}

// fitSummary, fitWarning, showParts, the confidence floor: static/advice.js.

// Show the first chosen file in `img` (and its .boxdraw block: box overlay, hint, Clear button).
function previewOnChange(input, img) {
  const shown = img.closest(".boxdraw") || img;
  input.addEventListener("change", () => {
    const f = input.files[0];
    if (img.src.startsWith("blob:")) URL.revokeObjectURL(img.src);
    if (!f) { shown.hidden = true; img.removeAttribute("src"); return; }
    img.src = URL.createObjectURL(f);
    shown.hidden = false;
  });
}

// ---------------------------------------------------------------- decisions

const VERDICT = { same: "Same vehicle", different: "Different vehicles", unsure: "Unsure" };
function fmtP(p) {
  return p === null || p === undefined ? "n/a" : p.toFixed(3);
}

// ---------------------------------------------------------------- evidence (app.services.evidence)

const CUE_LABEL = { nmd: "relit appearance (NMD)", colour: "paint colour (ΔE2000)", shape: "proportions", detail: "details (lamps, grille, trim)" };
// What each cue measures, as the row's tooltip (engine/evidence: cues.py, colour.py, shape.py, detail.py).
const CUE_HELP = {
  nmd: "normalized matching distance of the reference relit into the target's pose and light (0 = identical up to brightness)",
  colour: "ΔE2000 between the two paints as the cue compares them: lightness counts half and keeps the order of the two " +
    "photographs' readings, so it can differ from the ΔE between the two swatches shown",
  shape: "distance between the proportions read from each image (a class cue: many vehicles share them)",
  detail: "distance between the vehicle's own edges and dark details per surface cell, where both images saw them",
};
function cueValue(name, v) {
  if (v === null || v === undefined) return "not seen";
  return name === "nmd" ? fmtNmd(v) : v.toFixed(name === "colour" ? 1 : 2);
}
function cueSide(llr) {
  if (llr === null || llr === undefined || Math.abs(llr) < 0.05) return "says little";
  const how = Math.abs(llr) >= 2 ? "strongly " : "";
  return llr > 0 ? `${how}for same` : `${how}for different`;
}
// The evidence behind a decision: one row per cue, what it measured and which way it pulled.
function showEvidence(table, evidence) {
  table.hidden = !evidence;
  const body = $("tbody", table);
  body.replaceChildren();
  if (!evidence) return;
  for (const [name, c] of Object.entries(evidence.cues)) {
    const tr = document.createElement("tr");
    tr.className = c.llr > 0.05 ? "for-same" : c.llr < -0.05 ? "for-different" : "";
    for (const text of [CUE_LABEL[name] || name, cueValue(name, c.value), cueSide(c.llr),
      c.llr === null ? "–" : (c.llr > 0 ? "+" : "") + c.llr.toFixed(2)]) {
      const td = document.createElement("td");
      td.textContent = text;
      tr.appendChild(td);
    }
    if (CUE_HELP[name]) tr.firstChild.title = CUE_HELP[name];
    body.appendChild(tr);
  }
}
// The cue that pulled hardest each way, in words (the decision is their sum).
function evidenceText(ev) {
  const cues = Object.entries(ev.cues).filter(([, c]) => typeof c.llr === "number");
  const strongest = (sign) => cues.filter(([, c]) => sign * c.llr > 0.05).sort((a, b) => sign * (b[1].llr - a[1].llr))[0];
  const pro = strongest(1), con = strongest(-1);
  const bits = [];
  if (pro) bits.push(`the ${CUE_LABEL[pro[0]] || pro[0]} speaks for one vehicle`);
  if (con) bits.push(`the ${CUE_LABEL[con[0]] || con[0]} for two`);
  return bits.length ? `Weighing every cue: ${bits.join(", ")}.` : "No cue says much either way.";
}

// Why the answer is what it is, in one or two sentences.
function whyText(m) {
  const confs = [["reference", m.reference], ["target", m.target]]
    .filter(([, f]) => typeof f.confidence === "number" && f.confidence < fitFloor(f)).map(([w]) => w);
  const parts = [];
  if (m.nmd === null) parts.push("The two views share too few pixels to compare.");
  if (m.decision === "unsure" && confs.length) {
    const noBox = confs.filter((w) => !m.boxes[w]);
    parts.push(`The fit of the ${confs.join(" and the ")} is uncertain, so the NMD says little` +
      (noBox.length ? `; draw the vehicle's box on the ${noBox.join(" and the ")} and try again.` : " (with the box given: check the overlays)."));
  } else if (m.evidence) {
    parts.push(evidenceText(m.evidence));
  } else if (m.decision === "unsure") {
    parts.push("The NMD lies between what same and different vehicles usually give.");
  }
  const worst = m.residuals && m.residuals.most_different;
  if (worst && !(m.residuals.regions[worst] && typeof m.residuals.regions[worst].value === "number")) return parts.join(" ");
  if (worst) {
    const r = m.residuals.regions[worst];
    parts.push(`They differ most at the ${PART_LABEL[worst] || worst} (${r.value.toFixed(2)}).`);
  }
  return parts.join(" ");
}

// ---------------------------------------------------------------- tabs

let currentTab = null;

function showTab(name) {
  document.querySelectorAll(".tab[data-tab]").forEach((t) => t.classList.toggle("active", t.dataset.tab === name));
  document.querySelectorAll(".panel").forEach((p) => p.classList.toggle("active", p.id === `panel-${name}`));
  if (currentTab !== null && currentTab !== name) setStatus(""); // another tab's news is not about this one
  currentTab = name;
  if (name === "galleries") loadGalleries();
  if (name === "reports") loadReports(); // static/reports.js
  history.replaceState(null, "", `#${name}`);
}

// ---------------------------------------------------------------- match

async function onMatch(ev) {
  ev.preventDefault();
  const form = ev.target;
  const m = await postForm(form, "/v1/match", $("#match-button"), "Matching…",
    "Fitting both images and relighting the reference…");
  if (!m) return;
  m.boxes = { reference: boxGiven(form, "reference_bbox"), target: boxGiven(form, "target_bbox") };
  $("#match-result").hidden = false;
  const verdict = VERDICT[m.decision] || ""; // an answer without a decision (older server): NMD only
  $("#match-verdict").hidden = !verdict;
  $("#match-decision").textContent = verdict;
  $("#match-verdict").className = `verdict ${m.decision || ""}`;
  $("#match-psame").textContent = fmtP(m.p_same);
  $("#match-why").textContent = verdict ? whyText(m) : "";
  showEvidence($("#match-evidence"), m.evidence);
  if (m.previews.residual) $("#match-residual").src = m.previews.residual; else $("#match-residual").removeAttribute("src");
  showParts($("#match-parts"), m.residuals);
  $("#match-nmd").textContent = fmtNmd(m.nmd);
  paintBar($("#match-nmd-bar"), m.nmd);
  // Template views: how much of the NMD comes from comparing under every car template (the
  // previews always show the reference's own template).
  const views = m.template_views ? Object.keys(m.reference.template_views).join(", ") : "";
  $("#match-templates").textContent = !m.template_views ? ""
    : m.shared_weight > 0
      ? `The templates were close calls, so the NMD leans ${Math.round(100 * m.shared_weight)} % on comparing the two ` +
        `under each car template (${views}); under the reference's own template (${m.reference.model}, shown below) ` +
        `it is ${fmtNmd(m.own_template_nmd)}.`
      : `Both templates were clear choices: compared under the reference's own template (${m.reference.model}); ` +
        `each car template (${views}) was fitted too, for close calls.`;
  $("#match-relit").src = m.previews.relit;
  $("#match-relit-note").innerHTML = relitNote(m); // advice.js: what the checker means, when to distrust it
  $("#match-tgt-rerendered").src = m.previews.target_rerendered;
  $("#match-ref-overlay").src = m.previews.reference_overlay || "";
  $("#match-tgt-overlay").src = m.previews.target_overlay || "";
  $("#match-ref-fit").innerHTML = fitSummary("Reference", m.reference, m.boxes.reference);
  $("#match-tgt-fit").innerHTML = fitSummary("Target", m.target, m.boxes.target);
  setStatus(verdict ? `Matched: ${verdict.toLowerCase()} (p_same ${fmtP(m.p_same)}, NMD ${fmtNmd(m.nmd)}).`
    : `Matched: NMD ${fmtNmd(m.nmd)} (lower means more alike).`, "ok");
}

// ---------------------------------------------------------------- galleries

async function loadGalleries() {
  let res;
  try {
    res = await api("GET", "/v1/galleries");
  } catch (e) {
    setStatus(e.message, "error");
    return;
  }
  const list = $("#gallery-list");
  list.replaceChildren();
  $("#galleries-empty").hidden = res.data.length > 0;
  for (const g of res.data) list.appendChild(galleryCard(g));
}

function galleryCard(g) {
  const node = $("#gallery-card").content.firstElementChild.cloneNode(true);
  node.dataset.id = g.id;
  $(".g-name", node).textContent = g.name;
  $(".g-spectrum", node).textContent = g.spectrum;
  showCount(node, g.image_count);
  $(".g-delete", node).addEventListener("click", () => deleteGallery(g));
  $(".enroll", node).addEventListener("submit", (ev) => enroll(ev, g, node));
  enrolPreviews(node); // static/enrol.js: one preview and one box per chosen file
  loadThumbs(g, node);
  return node;
}

function showCount(node, n) {
  $(".g-count", node).textContent = `${n} image${n === 1 ? "" : "s"}`;
}

// Refresh one card in place (count + thumbnails): the other cards keep what the user chose.
async function refreshCard(g, node) {
  try {
    const res = await api("GET", `/v1/galleries/${g.id}`);
    g.image_count = res.data.image_count;
    showCount(node, g.image_count);
  } catch (e) {
    setStatus(e.message, "error");
  }
  await loadThumbs(g, node);
}

async function loadThumbs(g, node) {
  const box = $(".thumbs", node);
  try {
    const res = await api("GET", `/v1/galleries/${g.id}/images`);
    await confidenceFloor(g.spectrum); // the flag on low-confidence fits
    box.replaceChildren();
    for (const img of res.data) {
      box.appendChild(enrolledThumb(img, async () => {
        try {
          await api("DELETE", `/v1/images/${img.id}`);
          setStatus(`Removed ${img.filename}.`, "ok");
          refreshCard(g, node);
        } catch (e) { setStatus(e.message, "error"); }
      }, () => openRefit(g, node, img, () => refreshCard(g, node)))); // static/enrol.js
    }
  } catch (e) {
    setStatus(e.message, "error");
  }
}

async function createGallery(ev) {
  ev.preventDefault();
  const name = $("#gallery-name").value.trim();
  const spectrum = $("#gallery-spectrum").value;
  const res = await busy($("#gallery-create"), "Creating…", () => api("POST", "/v1/galleries", { name, spectrum }));
  if (!res) return;
  $("#gallery-name").value = "";
  setStatus(`Created gallery “${res.data.name}”.`, "ok");
  loadGalleries();
}

async function deleteGallery(g) {
  if (!confirm(`Delete gallery “${g.name}” and its ${g.image_count} image(s)?`)) return;
  try {
    await api("DELETE", `/v1/galleries/${g.id}`);
    setStatus(`Deleted gallery “${g.name}”.`, "ok");
    loadGalleries();
  } catch (e) {
    setStatus(e.message, "error");
  }
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function enroll(ev, g, node) {
  ev.preventDefault();
  const input = $("input[type=file]", ev.target);
  if (!input.files.length) { setStatus("Choose one or more images to enroll first.", "error"); return; }
  const fd = new FormData();
  for (const f of input.files) fd.append("image", f, f.name);
  for (const b of enrolBoxes(node, input.files.length)) fd.append("bbox", b);
  await confidenceFloor(g.spectrum);
  const started = Date.now();
  let refused = [];
  const bar = $(".g-progress", node);
  const text = $(".g-progress-text", node);
  bar.hidden = false;
  bar.max = input.files.length;
  bar.value = 0;
  text.textContent = `fitting 0 of ${input.files.length}…`;
  setStatus(`Enrolling ${input.files.length} image(s) into “${g.name}”…`);
  const button = $("button[type=submit]", ev.target);
  const pid = newProgressId(); // static/progress.js: the stage line under the bar
  const follow = followProgress(pid, $(".g-stage", node));
  const ok = await busy(button, "Enrolling…", async () => {
    const res = await api("POST", `/v1/galleries/${g.id}/images`, fd, { "X-Progress-Id": pid });
    refused = res.data.refused || []; // a mixed batch: the unreadable files, with their reasons
    const total = input.files.length;
    if (res.status === 202) {
      for (;;) {
        const job = (await api("GET", `/v1/jobs/${res.data.job}`)).data;
        bar.value = job.done + refused.length;
        const left = job.done ? Math.round(((Date.now() - started) / 1000 / job.done) * (job.total - job.done)) : null;
        text.textContent = `fitted ${job.done} of ${job.total}` + (left && job.done < job.total ? `, about ${left} s left` : "");
        if (job.state === "done" || job.state === "failed") {
          const problems = [...refused, ...((job.result && job.result.errors) || [])];
          showRefused(node, problems);
          if (job.state === "failed") throw new Error(job.error);
          return enrolOutcome(total, job.total - problems.length + refused.length, problems);
        }
        await sleep(300);
      }
    }
    bar.value = bar.max;
    showRefused(node, refused);
    return enrolOutcome(total, 1, refused);
  });
  follow.stop();
  bar.hidden = true;
  // The error is written on the card too, where the user is looking (the card may be far below the status line).
  text.textContent = ok ? "" : $("#status").textContent;
  text.classList.toggle("error-inline", !ok);
  if (ok) {
    input.value = "";
    input.dispatchEvent(new Event("change")); // hide the preview of the enrolled files
    await refreshCard(g, node);
    setStatus(ok, "ok");
  }
}

// Recognize: static/recognize.js (onRecognize).

// ---------------------------------------------------------------- start

function init() {
  const key = $("#api-key");
  key.value = localStorage.getItem("vmatch-api-key") || "";
  key.addEventListener("change", () => localStorage.setItem("vmatch-api-key", key.value));
  document.querySelectorAll(".tab[data-tab]").forEach((t) => t.addEventListener("click", () => showTab(t.dataset.tab)));
  for (const [file, preview, box] of [["#match-reference", "#match-reference-preview", "[name=reference_bbox]"],
    ["#match-target", "#match-target-preview", "[name=target_bbox]"],
    ["#recognize-probe", "#recognize-probe-preview", "#recognize-form [name=bbox]"],
    ["#fit-image", "#fit-image-preview", "#fit-bbox"]]) {
    previewOnChange($(file), $(preview));
    attachBoxDrawing($(preview), $(box));
  }
  $("#match-form").addEventListener("submit", onMatch);
  $("#gallery-form").addEventListener("submit", createGallery);
  $("#recognize-form").addEventListener("submit", onRecognize);
  $("#fit-form").addEventListener("submit", onFit); // static/fit.js
  const fromHash = () => {
    const name = location.hash.slice(1);
    showTab(["match", "fit", "galleries", "recognize", "reports"].includes(name) ? name : "match");
  };
  window.addEventListener("hashchange", fromHash);
  fromHash();
}

document.addEventListener("DOMContentLoaded", init);
