// Recognize: fit a probe, rank the galleries, and tell one story. The headline, each row's
// verdict, p_same and the status line all come from the server's calibrated decision of the
// ranked rows (open_set is rank 1's decision under the same rule): "not enrolled" is said only
// when rank 1's decision is "different". Uses app.js's and advice.js's helpers.
"use strict";

const OPEN_SET_TEXT = {
  same: (name, p) => `Enrolled: this is ${name} (p_same ${p}).`,
  unsure: (name, p) => `Unsure: the nearest gallery is ${name}, but not a confident match (p_same ${p}); ` +
    "the probe may or may not be enrolled. The nearest galleries are listed below.",
  different: (name, p) => `Not enrolled: even the best gallery, ${name}, is a different vehicle (p_same ${p}). ` +
    "The nearest galleries are listed below.",
};

// The rank-1 decision, from the ranked rows (the rule the server applied to each), with open_set's
// record of it as a fallback for an answer without per-row decisions.
function rankOneDecision(r) {
  const best = r.matches[0];
  if (best && best.decision) return { decision: best.decision, p_same: best.p_same, name: best.gallery_name };
  const os = r.open_set;
  if (os) return { decision: os.decision, p_same: os.p_same, name: os.gallery_name };
  return null;
}

function sentence(html) {
  const t = html.trim();
  return /[.!?]$/.test(t.replace(/<[^>]*>/g, "").trim()) ? t : `${t}.`;
}

async function onRecognize(ev) {
  ev.preventDefault();
  const form = ev.target;
  const r = await postForm(form, "/v1/recognize", $("#recognize-button"), "Recognizing…",
    "Fitting the probe and comparing it with every enrolled image…");
  if (!r) return;
  $("#recognize-result").hidden = false;
  $("#recognize-summary").innerHTML = `${sentence(fitSummary("Probe", r.probe, boxGiven(form, "bbox")))} Compared with ` +
    `${r.compared} enrolled image${r.compared === 1 ? "" : "s"} in ${r.timings_ms.rank.toFixed(0)} ms. ` +
    (r.matches.some((m) => m.evidence)
      ? "Galleries are ranked as whole vehicles by all the evidence (relit appearance, paint colour, proportions, details), best first."
      : "Galleries are ranked by NMD; p_same also weighs how sure both fits are, so it need not fall as the NMD rises.");
  const top = rankOneDecision(r);
  const osEl = $("#recognize-openset");
  if (top && OPEN_SET_TEXT[top.decision]) {
    osEl.className = `verdict ${top.decision}`;
    osEl.textContent = OPEN_SET_TEXT[top.decision](top.name ? `“${top.name}”` : "no gallery", fmtP(top.p_same));
    const laterSame = r.matches.slice(1).find((m) => m.decision === "same");
    if (top.decision !== "same" && laterSame) {
      osEl.textContent += ` “${laterSame.gallery_name}”, further down, is a confident match (p_same ${fmtP(laterSame.p_same)}).`;
    }
  } else {
    osEl.className = "verdict";
    osEl.textContent = "";
  }
  const list = $("#recognize-list");
  list.replaceChildren();
  r.matches.forEach((m, i) => {
    const li = document.createElement("li");
    if (i === 0) li.classList.add("best");
    li.dataset.decision = m.decision || "";
    li.innerHTML = `<span class="rank">${i + 1}</span>
      <div class="who"><b></b> <span class="pill verdict-pill ${m.decision || ""}"></span>
        <span class="muted">NMD ${fmtNmd(m.nmd)}, p_same ${fmtP(m.p_same)}</span><div class="bar"><div class="bar-fill"></div></div>
        <span class="cues muted"></span></div>
      <img class="thumb-img" alt="best enrolled image">
      <img class="relit" alt="enrolled image relit in the probe's pose">`;
    $(".who b", li).textContent = m.gallery_name;
    $(".verdict-pill", li).textContent = VERDICT[m.decision] || "";
    paintBar($(".bar-fill", li), m.nmd);
    if (m.evidence) $(".cues", li).textContent = evidenceText(m.evidence); // app.js
    $(".thumb-img", li).src = `/v1/images/${m.image_id}/thumbnail.png`;
    const relit = $(".relit", li);
    if (m.previews.relit) relit.src = m.previews.relit; else relit.remove();
    list.appendChild(li);
  });
  if (!r.matches.length) { setStatus("No comparable gallery.", "ok"); return; }
  const tail = !top ? "" : top.decision === "same" ? " Enrolled." : top.decision === "unsure" ? " Unsure." : " Not enrolled.";
  setStatus(`Best match: “${r.matches[0].gallery_name}” (NMD ${fmtNmd(r.matches[0].nmd)}, p_same ` +
    `${fmtP(r.matches[0].p_same)}).${tail}`, "ok");
}
