// vmatch viewer: draw the vehicle box by dragging on an uploaded image (Match, Recognize, enrolment).
"use strict";

const MIN_DRAG_PX = 4; // a drag less than 4 screen px wide or tall is a click: it sets no box

// Drag on the preview `img` (inside .boxframe, with its .box overlay) to fill `input` with the
// box "x,y,w,h" in the image's natural pixels; typing a box draws it; Clear box or Escape clears both.
function attachBoxDrawing(img, input) {
  const frame = img.parentElement;
  const overlay = frame.querySelector(".box");
  const clamp = (v, lo, hi) => Math.min(hi, Math.max(lo, v));
  let drag = null; // while dragging: where it began, on screen and in image pixels

  // A pointer position -> a point in natural pixels, clamped to the image. The displayed image
  // (its content box: inside any border) spans naturalWidth x naturalHeight pixels.
  function toImage(ev) {
    const r = img.getBoundingClientRect();
    const x = (ev.clientX - r.left - img.clientLeft) * img.naturalWidth / img.clientWidth;
    const y = (ev.clientY - r.top - img.clientTop) * img.naturalHeight / img.clientHeight;
    return [clamp(x, 0, img.naturalWidth), clamp(y, 0, img.naturalHeight)];
  }

  // Two corners -> [x, y, w, h] with integer edges.
  function boxFrom([ax, ay], [bx, by]) {
    const x0 = Math.round(Math.min(ax, bx)), y0 = Math.round(Math.min(ay, by));
    return [x0, y0, Math.round(Math.max(ax, bx)) - x0, Math.round(Math.max(ay, by)) - y0];
  }

  function parse(text) {
    const v = text.split(",").map((t) => (t.trim() === "" ? NaN : Number(t)));
    return v.length === 4 && v.every(Number.isFinite) && v[2] > 0 && v[3] > 0 ? v : null;
  }

  // Place the overlay in percent of the image, so it stays aligned at any displayed size.
  function draw(box) {
    const W = img.naturalWidth, H = img.naturalHeight;
    const [x0, y0] = box ? [clamp(box[0], 0, W), clamp(box[1], 0, H)] : [0, 0];
    const [x1, y1] = box ? [clamp(box[0] + box[2], 0, W), clamp(box[1] + box[3], 0, H)] : [0, 0];
    overlay.hidden = !W || !H || x1 <= x0 || y1 <= y0;
    if (overlay.hidden) return;
    Object.assign(overlay.style, { left: `${100 * x0 / W}%`, top: `${100 * y0 / H}%`,
      width: `${100 * (x1 - x0) / W}%`, height: `${100 * (y1 - y0) / H}%` });
  }

  const redraw = () => draw(parse(input.value));
  const clear = () => { drag = null; input.value = ""; draw(null); };

  frame.addEventListener("pointerdown", (ev) => {
    if (ev.button !== 0 || !img.naturalWidth) return;
    ev.preventDefault(); // no native image drag or text selection
    frame.focus({ preventScroll: true });
    frame.setPointerCapture(ev.pointerId);
    drag = { x: ev.clientX, y: ev.clientY, at: toImage(ev) };
  });
  frame.addEventListener("pointermove", (ev) => {
    if (drag) draw(boxFrom(drag.at, toImage(ev)));
  });
  frame.addEventListener("pointerup", (ev) => {
    if (!drag) return;
    const box = boxFrom(drag.at, toImage(ev));
    const moved = Math.abs(ev.clientX - drag.x) >= MIN_DRAG_PX && Math.abs(ev.clientY - drag.y) >= MIN_DRAG_PX;
    drag = null;
    if (moved && box[2] > 0 && box[3] > 0) {
      input.value = box.join(",");
      const details = input.closest("details");
      if (details) details.open = true; // show the numbers
    }
    redraw();
  });
  frame.addEventListener("pointercancel", () => { drag = null; redraw(); });
  for (const el of [frame, input]) el.addEventListener("keydown", (ev) => { if (ev.key === "Escape") clear(); });
  img.closest(".boxdraw").querySelector(".box-clear").addEventListener("click", clear);
  input.addEventListener("input", redraw);
  img.addEventListener("load", redraw);
}
