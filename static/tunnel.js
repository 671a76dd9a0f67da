// Live tunnel page: detections polled from /v1/tunnels/{id}/events, final matches from the
// server-sent-event stream /v1/tunnels/{id}/stream (both crops, confidence, deciding stage).
(() => {
  "use strict";
  const $ = (id) => document.getElementById(id);
  const state = { id: null, lastEvent: 0, nEvents: 0, nMatches: 0, source: null, timer: null };

  function status(text) { $("status").textContent = text; }

  async function getJSON(url) {
    const r = await fetch(url);
    const body = await r.json().catch(() => ({}));
    if (!r.ok) throw new Error(body.detail || `${url} answered ${r.status}`);
    return body;
  }

  function cropURL(camera, id) {
    return `/v1/tunnels/${state.id}/cameras/${encodeURIComponent(camera)}/crops/${encodeURIComponent(id)}`;
  }

  function img(camera, id, hasCrop) {
    if (!hasCrop) { const s = document.createElement("span"); s.className = "muted"; s.textContent = "(signature)"; return s; }
    const i = document.createElement("img");
    i.src = cropURL(camera, id); i.alt = `${camera} ${id}`; i.loading = "lazy";
    i.onerror = () => { i.replaceWith(Object.assign(document.createElement("span"), { className: "muted", textContent: "(signature)" })); };
    return i;
  }

  function counts() { $("counts").textContent = `${state.nEvents} detections, ${state.nMatches} final matches`; }

  async function pollEvents() {
    if (!state.id) return;
    try {
      const evs = await getJSON(`/v1/tunnels/${state.id}/events?since=${state.lastEvent}&limit=500`);
      const ul = $("events");
      for (const e of evs) {
        state.lastEvent = e.seq; state.nEvents += 1;
        const li = document.createElement("li");
        li.dataset.seq = e.seq;
        li.append(img(e.camera, e.id, e.has_crop));
        const t = document.createElement("span");
        t.textContent = `${e.camera} · ${e.id} · t ${e.t.toFixed(2)} s` + (e.speed_kmh ? ` · ${e.speed_kmh.toFixed(0)} km/h` : "");
        li.append(t);
        ul.prepend(li);
        while (ul.children.length > 200) ul.lastChild.remove();
      }
      if (evs.length) counts();
    } catch (err) { status(err.message); }
  }

  function addMatch(m) {
    state.nMatches += 1;
    const tr = document.createElement("tr");
    tr.dataset.seq = m.seq;
    const cell = (...nodes) => { const td = document.createElement("td"); td.append(...nodes); tr.append(td); };
    cell(img(m.from.camera, m.from.id, true));
    cell(`${m.from.camera} ${m.from.id}`);
    cell(img(m.to.camera, m.to.id, true));
    cell(`${m.to.camera} ${m.to.id}`);
    const bar = document.createElement("span");
    bar.className = "bar"; bar.style.width = `${Math.round(80 * m.confidence)}px`;
    cell(bar, ` ${(100 * m.confidence).toFixed(0)} %`);
    cell(m.stage === 2 ? "re-ranked" : "timing + signatures");
    $("matches").prepend(tr);
    counts();
  }

  function open(id) {
    if (state.source) state.source.close();
    clearInterval(state.timer);
    Object.assign(state, { id, lastEvent: 0, nEvents: 0, nMatches: 0 });
    $("events").textContent = ""; $("matches").textContent = ""; counts();
    if (!id) return;
    history.replaceState(null, "", `?id=${encodeURIComponent(id)}`);
    state.source = new EventSource(`/v1/tunnels/${id}/stream`);
    state.source.addEventListener("match", (ev) => addMatch(JSON.parse(ev.data)));
    state.source.onerror = () => status("stream interrupted; reconnecting …");
    state.source.onopen = () => status(`Live: tunnel ${id}`);
    pollEvents();
    state.timer = setInterval(pollEvents, 500);
  }

  async function refresh() {
    try {
      const list = await getJSON("/v1/tunnels");
      const sel = $("tunnel");
      const want = new URLSearchParams(location.search).get("id") || state.id || (list[0] && list[0].id);
      sel.textContent = "";
      for (const t of list) {
        const o = document.createElement("option");
        o.value = t.id; o.textContent = `${t.name} (${t.cameras.length} cameras)`;
        sel.append(o);
      }
      if (!list.length) { status("No tunnel yet: create one below (or POST /v1/tunnels, or vmatch handover replay)."); return; }
      sel.value = want;
      if (sel.value !== state.id) open(sel.value);
    } catch (err) { status(err.message); }
  }

  // "cam1:0, cam2:500" -> [{id: "cam1", position_m: 0}, ...]; a sentence when it does not parse.
  function parseCameras(text) {
    const cams = text.split(",").map((s) => s.trim()).filter(Boolean).map((s) => {
      const m = s.match(/^([^:\s]+)\s*:\s*(-?[0-9]+(?:\.[0-9]+)?)$/);
      if (!m) throw new Error(`Camera “${s}” should read id:position, e.g. cam1:0.`);
      return { id: m[1], position_m: Number(m[2]) };
    });
    if (cams.length < 2) throw new Error("A tunnel needs two or more cameras, e.g. cam1:0, cam2:500.");
    return cams;
  }

  async function create(ev) {
    ev.preventDefault();
    const err = $("create-error");
    err.textContent = "";
    try {
      const body = { name: $("create-name").value.trim(), cameras: parseCameras($("create-cameras").value),
        v_min_kmh: Number($("create-vmin").value), v_max_kmh: Number($("create-vmax").value) };
      const r = await fetch("/v1/tunnels", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
      const out = await r.json().catch(() => ({}));
      if (!r.ok) throw new Error(typeof out.detail === "string" ? out.detail : `The server answered ${r.status}.`);
      history.replaceState(null, "", `?id=${encodeURIComponent(out.id)}`);
      await refresh();
      status(`Created tunnel “${out.name}”; live: tunnel ${out.id}`);
    } catch (e) { err.textContent = e.message; }
  }

  $("create-form").addEventListener("submit", create);
  $("tunnel").addEventListener("change", (e) => open(e.target.value));
  $("refresh").addEventListener("click", refresh);
  refresh();
})();
