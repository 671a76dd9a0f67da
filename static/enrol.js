// Enrolment a person can check: one preview per chosen file, each with its own drawn box; each
// enrolled image's card shows the fitted box, model, pose and confidence, low-confidence fits
// flagged; a mixed batch lists the refused files with their reasons. Uses app.js's and
// advice.js's helpers (and boxdraw.js's attachBoxDrawing).
"use strict";

// One .boxdraw block per chosen file, each with its own hidden box input (class per-box).
function enrolPreviews(node) {
  const input = $(".enroll input[type=file]", node);
  const holder = $(".enroll-previews", node);
  input.addEventListener("change", () => {
    for (const img of holder.querySelectorAll("img")) URL.revokeObjectURL(img.src);
    holder.replaceChildren();
    [...input.files].forEach((f, i) => {
      const block = document.createElement("div");
      block.className = "boxdraw per-image";
      block.innerHTML = `<div class="boxframe" tabindex="0"><img class="upload-preview enroll-preview" draggable="false">` +
        `<div class="box" hidden></div></div><input class="per-box" hidden><p class="hint"><span class="fname"></span> ` +
        `<button type="button" class="box-clear">Clear box</button></p>`;
      const img = $("img", block);
      img.alt = `image ${i + 1} to enroll: ${f.name}`;
      img.src = URL.createObjectURL(f);
      $(".fname", block).textContent = f.name;
      holder.appendChild(block);
      attachBoxDrawing(img, $(".per-box", block));
    });
    holder.hidden = !input.files.length;
  });
}

// The bbox form fields to send: one per image when any image has its own box (the typed box, or
// none, for the others), else the typed box for all (or nothing).
function enrolBoxes(node, n) {
  const typed = $(".enroll input.bbox", node).value.trim();
  const own = [...node.querySelectorAll(".enroll-previews .per-box")].map((el) => el.value.trim());
  if (own.length === n && own.some(Boolean)) return own.map((b) => b || typed);
  return typed ? [typed] : [];
}

// "Enrolled 1 of 2; refused: notes.png: not an image." from the errors and refused lists.
function enrolOutcome(total, enrolled, problems) {
  const head = problems.length ? `Enrolled ${enrolled} of ${total}` : `Enrolled ${enrolled} image${enrolled === 1 ? "" : "s"}`;
  if (!problems.length) return `${head}.`;
  return `${head}; refused: ${problems.map((p) => `${p.filename}: ${p.detail}`).join("; ")}`;
}

function showRefused(node, problems) {
  const list = $(".g-refused", node);
  list.replaceChildren();
  for (const p of problems) {
    const li = document.createElement("li");
    li.textContent = `${p.filename}: ${p.detail}`;
    list.appendChild(li);
  }
  list.hidden = !problems.length;
}

// One enrolled image: its thumbnail with the fitted box drawn, model, pose and confidence.
function enrolledThumb(img, onDelete, onRefit) {
  const fit = img.fit;
  const wrap = document.createElement("figure");
  wrap.className = "thumb";
  wrap.dataset.image = img.id;
  const frame = document.createElement("div");
  frame.className = "thumb-frame";
  const el = document.createElement("img");
  el.src = `/v1/images/${img.id}/overlay.png`; // the fitted template's edges over the image
  el.onerror = () => { el.onerror = null; el.src = img.thumbnail; }; // no full fit stored: the plain thumbnail
  el.loading = "lazy";
  el.alt = `${img.filename} with its fitted template`;
  frame.appendChild(el);
  if (fit.bbox && img.width && img.height) {
    const [x, y, w, h] = fit.bbox;
    const box = document.createElement("div");
    box.className = "fit-box";
    Object.assign(box.style, { left: `${(100 * x) / img.width}%`, top: `${(100 * y) / img.height}%`,
      width: `${(100 * w) / img.width}%`, height: `${(100 * h) / img.height}%` });
    frame.appendChild(box);
  }
  const conf = typeof fit.confidence === "number" ? fit.confidence : null;
  const low = conf !== null && conf < fitFloor(fit);
  if (low) wrap.classList.add("low-confidence");
  const cap = document.createElement("figcaption");
  cap.innerHTML = `<b></b> ${azimuth(fit.pose.azimuth_deg)}°<br>${conf === null ? "confidence n/a"
    : `confidence ${Math.round(100 * conf)} %`}${low ? ' <span class="unsure">uncertain: check the overlay, or refit it with a box</span>' : ""}`;
  $("b", cap).textContent = fit.category || fit.model;
  cap.title = `${img.filename}: ${fit.model}, azimuth ${azimuth(fit.pose.azimuth_deg)}°, elevation ` +
    `${fit.pose.elevation_deg.toFixed(0)}°${conf === null ? "" : `, confidence ${Math.round(100 * conf)} %`}`;
  const del = document.createElement("button");
  del.type = "button";
  del.textContent = "×";
  del.title = "Remove this image";
  del.addEventListener("click", onDelete);
  frame.appendChild(del); // on the image's corner, whatever the caption's width
  const refit = document.createElement("button");
  refit.type = "button";
  refit.className = `refit-open${low ? " primary" : ""}`;
  refit.textContent = "Refit with a box";
  refit.addEventListener("click", onRefit);
  wrap.append(frame, cap, refit);
  return wrap;
}

// Refit one enrolled image with a drawn box: its original shown in the card to draw on; Refit
// enrols the original again with that box, then removes the old image (the gallery keeps one).
function openRefit(g, node, img, done) {
  const old = $(".refit", node);
  if (old) old.remove();
  const block = document.createElement("div");
  block.className = "refit boxdraw";
  block.dataset.image = img.id;
  block.innerHTML = `<p class="hint">Draw the vehicle's box on <b></b>, then refit it.</p>` +
    `<div class="boxframe" tabindex="0"><img class="upload-preview refit-preview" draggable="false"><div class="box" hidden></div></div>` +
    `<input class="refit-box" hidden> <button type="button" class="primary refit-go">Refit with this box</button> ` +
    `<button type="button" class="box-clear">Clear box</button> <button type="button" class="refit-cancel">Cancel</button>` +
    `<div class="stage-box" hidden><progress max="1"></progress><p class="stage-line" role="status"></p></div>`;
  $("b", block).textContent = img.filename;
  const pic = $("img", block);
  pic.alt = `${img.filename}, to draw its box on`;
  pic.src = `/v1/images/${img.id}/original`;
  attachBoxDrawing(pic, $(".refit-box", block));
  $(".refit-cancel", block).addEventListener("click", () => block.remove());
  $(".refit-go", block).addEventListener("click", async () => {
    const box = $(".refit-box", block).value.trim();
    if (!box) { setStatus("Draw the vehicle's box first.", "error"); return; }
    const pid = newProgressId(); // static/progress.js: the stage line under the bar
    const follow = followProgress(pid, $(".stage-box", block));
    const ok = await busy($(".refit-go", block), "Refitting…", async () => {
      const blob = await (await fetch(pic.src)).blob();
      const fd = new FormData();
      fd.append("image", blob, img.filename);
      fd.append("bbox", box);
      const res = await api("POST", `/v1/galleries/${g.id}/images`, fd, { "X-Progress-Id": pid });
      await api("DELETE", `/v1/images/${img.id}`);
      return res.data.images[0];
    });
    follow.stop();
    if (!ok) return;
    block.remove();
    const c = ok.fit.confidence;
    setStatus(`Refitted ${img.filename} with the box: ${ok.fit.category || ok.fit.model}, azimuth ` +
      `${azimuth(ok.fit.pose.azimuth_deg)}°${typeof c === "number" ? `, confidence ${Math.round(100 * c)} %` : ""}.`, "ok");
    done();
  });
  $(".thumbs", node).after(block);
}
