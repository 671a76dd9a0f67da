// Reports tab: the folders `vmatch evaluate` wrote (GET /v1/reports), each with its plots and a
// link to its page (/reports/NAME/). Uses app.js's $, api, setStatus.
"use strict";

async function loadReports() {
  const list = $("#report-list");
  let res;
  try {
    res = await api("GET", "/v1/reports");
  } catch (e) {
    list.replaceChildren(Object.assign(document.createElement("p"), { className: "error-inline", textContent: e.message }));
    return;
  }
  list.replaceChildren();
  $("#reports-empty").hidden = res.data.length > 0;
  for (const r of res.data) {
    const card = document.createElement("article");
    card.className = "card report";
    card.dataset.name = r.name;
    const head = document.createElement("header");
    const h = document.createElement("h2");
    const a = document.createElement("a");
    a.href = r.url;
    a.className = "report-open";
    a.textContent = r.name;
    h.append(a);
    const meta = document.createElement("span");
    meta.className = "muted";
    meta.textContent = `${r.experiment || "report"} · ${r.methods.join(", ") || "no methods"} · ` +
      `${r.files} files · ${r.modified_at.replace("T", " ").replace("+00:00", " UTC")}`;
    head.append(h, meta);
    const plots = document.createElement("div");
    plots.className = "report-plots";
    for (const url of r.plots || []) {
      const fig = document.createElement("figure");
      const link = Object.assign(document.createElement("a"), { href: url, target: "_blank" });
      const img = Object.assign(document.createElement("img"), { src: url, alt: url.split("/").pop(), loading: "lazy" });
      link.append(img);
      fig.append(link, Object.assign(document.createElement("figcaption"), { textContent: img.alt.replace(/\.png$/, "").replaceAll("_", " ") }));
      plots.append(fig);
    }
    if (!(r.plots || []).length) plots.append(Object.assign(document.createElement("p"), { className: "muted", textContent: "No plots in this report." }));
    card.append(head, plots);
    list.append(card);
  }
}
