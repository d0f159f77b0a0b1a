// Shared by both pages: the API's JSON errors, and a zoomable canvas showing one image in image pixels.
"use strict";

async function api(url, options) {
  const r = await fetch(url, options);
  if (!r.ok) {
    let detail = r.statusText;
    try {
      const body = await r.json();
      detail = typeof body.detail === "string" ? body.detail : JSON.stringify(body.detail);
    } catch (e) { /* not JSON */ }
    throw new Error(`${r.status}: ${detail}`);
  }
  return r;
}

const KP_COLOURS = ["#e8590c", "#f59f00", "#2f9e44", "#1971c2", "#6741d9", "#c2255c",
                    "#0c8599", "#e03131", "#5c940d", "#862e9c", "#364fc7"];

// An image drawn on a canvas at `zoom` (1 = the whole image fits the stage), overlays drawn by `paint(ctx, s)` with
// s = canvas pixels per image pixel. Points are in image pixels, COCO continuous coordinates.
class ImageView {
  constructor(stage, paint) {
    this.stage = stage;
    this.canvas = document.createElement("canvas");
    stage.replaceChildren(this.canvas);
    this.ctx = this.canvas.getContext("2d");
    this.paint = paint;
    this.image = null;
    this.zoom = 1;
  }

  async load(src) {
    const img = new Image();
    img.src = src;
    await img.decode();
    this.image = img;
    this.zoom = 1;
    this.fitStage();
  }

  // Zoom 1: the whole image fits the stage. Measured on load and resize only, so that scroll bars
  // appearing at a higher zoom never change the scale under the cursor.
  fitStage() {
    if (!this.image) return;
    this.canvas.width = this.canvas.height = 0;
    this.fit = Math.min((this.stage.clientWidth - 4) / this.image.naturalWidth,
                        (this.stage.clientHeight - 4) / this.image.naturalHeight);
    this.draw();
  }

  get scale() {
    return Math.min(this.fit * this.zoom, 8192 / Math.max(this.image.naturalWidth, this.image.naturalHeight));
  }

  setZoom(z) {
    this.zoom = Math.max(0.25, Math.min(16, z));
    this.draw();
  }

  draw() {
    if (!this.image) return;
    const s = this.scale;
    this.canvas.width = Math.round(this.image.naturalWidth * s);
    this.canvas.height = Math.round(this.image.naturalHeight * s);
    this.ctx.drawImage(this.image, 0, 0, this.canvas.width, this.canvas.height);
    this.paint(this.ctx, s);
  }

  // Mouse event -> [u, v] image pixels, clamped to the image.
  toImage(ev) {
    const r = this.canvas.getBoundingClientRect();
    const s = this.canvas.width / r.width / this.scale;
    const u = (ev.clientX - r.left) * s, v = (ev.clientY - r.top) * s;
    return [Math.min(Math.max(u, 0), this.image.naturalWidth), Math.min(Math.max(v, 0), this.image.naturalHeight)];
  }

  // [u, v] image pixels -> [x, y] viewport (client) pixels: for scripts and the browser test.
  toClient(u, v) {
    const r = this.canvas.getBoundingClientRect();
    const k = r.width / this.canvas.width * this.scale;
    return [r.left + u * k, r.top + v * k];
  }
}

// Drag on the view to draw a box; onBox([x, y, w, h]) in image pixels when the mouse is released.
function boxDragging(view, onBox, active = () => true) {
  let start = null;
  view.dragBox = null;
  view.canvas.addEventListener("pointerdown", ev => {
    if (ev.button !== 0 || !active(ev)) return;
    start = view.toImage(ev);
    ev.preventDefault();
  });
  window.addEventListener("pointermove", ev => {
    if (!start) return;
    const [u, v] = view.toImage(ev);
    view.dragBox = [Math.min(u, start[0]), Math.min(v, start[1]), Math.abs(u - start[0]), Math.abs(v - start[1])];
    view.draw();
  });
  window.addEventListener("pointerup", () => {
    if (!start) return;
    const box = view.dragBox;
    start = null;
    view.dragBox = null;
    if (box && box[2] >= 2 && box[3] >= 2) onBox(box.map(t => Math.round(t * 10) / 10));
    view.draw();
  });
}

function strokeBox(ctx, s, box, colour, dashed) {
  if (!box) return;
  ctx.save();
  ctx.strokeStyle = colour;
  ctx.lineWidth = 2;
  if (dashed) ctx.setLineDash([6, 4]);
  ctx.strokeRect(box[0] * s, box[1] * s, box[2] * s, box[3] * s);
  ctx.restore();
}
