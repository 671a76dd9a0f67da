// Stage-wise progress of a long request: the viewer sends X-Progress-Id with the POST and polls
// GET /v1/progress/{id} (app/api/routes/progress.py) meanwhile, showing a bar and one stage line
// under it: "Fitting the reference: pose search, paint and light — stage 3 of 8, about 12 s left".
// The estimate comes from the stage times measured on this server (running medians; a
// documented first guess before any). A server that does not know the id (another process,
// an older server) leaves the line at the elapsed time. Uses app.js's $ and api.
"use strict";

// A random id of 32 hex digits (crypto.getRandomValues works on plain-http pages too).
function newProgressId() {
  const b = new Uint8Array(16);
  crypto.getRandomValues(b);
  return Array.from(b, (x) => x.toString(16).padStart(2, "0")).join("");
}

function fmtSeconds(ms) {
  const s = Math.round(ms / 1000);
  if (s < 60) return `${s} s`;
  return `${Math.floor(s / 60)} min ${String(s % 60).padStart(2, "0")} s`;
}

// The stage line for one answer of GET /v1/progress/{id}.
function stageText(p) {
  const label = p.label.charAt(0).toUpperCase() + p.label.slice(1);
  if (p.state !== "running") return p.state === "done" ? "Done." : "Stopped on an error.";
  const step = p.stages_total ? `, stage ${Math.min(p.stages_done + 1, p.stages_total)} of ${p.stages_total}` : "";
  if (p.eta_ms === null || p.eta_ms === undefined) return `${label}${step}…`;
  const guess = p.measured ? "" : " (a first guess: this server has not timed these stages yet)";
  if (p.stage === "queued") return `${label} — then about ${fmtSeconds(p.eta_ms)}${guess}`;
  if (p.eta_ms < 1500 && p.stage_elapsed_ms > 3000) return `${label}${step} — taking longer than usual`;
  return `${label}${step} — about ${fmtSeconds(Math.max(1000, p.eta_ms))} left${guess}`;
}

// Follow progress `id` in `box` (an element holding a <progress> and a .stage-line) until
// `stop()` is called; `done()` resolves when the server says the work ended (for a job that
// goes on after its POST answered).
function followProgress(id, box) {
  const bar = box.querySelector("progress");
  const line = box.querySelector(".stage-line");
  const t0 = Date.now();
  let stopped = false;
  let known = false;
  let finish;
  const ended = new Promise((r) => { finish = r; });
  box.hidden = false;
  if (bar) { bar.removeAttribute("value"); bar.max = 1; }
  line.textContent = "Sending…";
  (async () => {
    while (!stopped) {
      let p = null;
      try {
        p = (await api("GET", `/v1/progress/${id}`)).data;
      } catch (e) { /* not known (yet, or here): keep the elapsed time */ }
      if (stopped) break;
      if (p) {
        known = true;
        line.textContent = stageText(p);
        line.dataset.stage = p.stage;
        if (bar && p.eta_ms !== null) bar.value = p.elapsed_ms / Math.max(1, p.elapsed_ms + p.eta_ms);
        if (p.state !== "running") { finish(p); break; }
      } else if (!known) {
        line.textContent = `Waiting for the server… ${Math.round((Date.now() - t0) / 1000)} s`;
      }
      await new Promise((r) => setTimeout(r, 700));
    }
    finish(null);
  })();
  return {
    stop() { stopped = true; box.hidden = true; line.textContent = ""; delete line.dataset.stage; },
    ended,
  };
}
