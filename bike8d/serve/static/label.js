// The Label page: per photo, each bicycle's box (and cyclist box) and 11 keypoints with visibility,
// saved through PUT /api/labels/NAME after every change (in order, one request at a time).
"use strict";

const $ = id => document.getElementById(id);
const N = 11;
const state = {
  info: null, images: [], index: -1, name: null, width: 0, height: 0, revision: null,
  bicycles: [], cur: 0, kp: 0, mode: "bicycle", undo: [], saving: Promise.resolve(), drag: null,
};

const emptyBicycle = () => ({ bbox_bicycle: null, bbox_cyclist: null, keypoints: Array.from({ length: N }, () => [0, 0, 0]) });
const bike = () => state.bicycles[state.cur];
const showError = e => { $("error").textContent = e ? String(e.message || e) : ""; };

const view = new ImageView($("stage"), (ctx, s) => {
  state.bicycles.forEach((b, i) => {
    const here = i === state.cur;
    ctx.globalAlpha = here ? 1 : 0.45;
    strokeBox(ctx, s, b.bbox_bicycle, "#17a34a", false);
    strokeBox(ctx, s, b.bbox_cyclist, "#f08c00", true);
    const kp = b.keypoints;
    ctx.lineWidth = 2;
    ctx.strokeStyle = "rgba(255,255,255,0.8)";
    for (const [a, c] of state.info.skeleton) {
      if (kp[a][2] > 0 && kp[c][2] > 0) {
        ctx.beginPath(); ctx.moveTo(kp[a][0] * s, kp[a][1] * s); ctx.lineTo(kp[c][0] * s, kp[c][1] * s); ctx.stroke();
      }
    }
    kp.forEach(([u, v, vis], k) => {
      if (vis === 0) return;
      ctx.beginPath();
      ctx.arc(u * s, v * s, here && k === state.kp ? 7 : 5, 0, 2 * Math.PI);
      ctx.fillStyle = KP_COLOURS[k];
      ctx.strokeStyle = vis === 2 ? "#000" : KP_COLOURS[k];
      if (vis === 2) ctx.fill();
      ctx.lineWidth = 2.5;
      ctx.stroke();
      ctx.fillStyle = "#fff";
      ctx.font = "bold 12px system-ui";
      ctx.fillText(String(k), u * s + 7, v * s - 6);
    });
  });
  ctx.globalAlpha = 1;
  strokeBox(ctx, s, view.dragBox, "#ffd43b", true);
});
window.bike8d = { view, state };

// --- saving ---------------------------------------------------------------------------------------
function payload() {
  return state.bicycles.filter(b => b.bbox_bicycle || b.bbox_cyclist).map(b => ({
    bbox_bicycle: b.bbox_bicycle, bbox: b.bbox_cyclist || b.bbox_bicycle, keypoints: b.keypoints,
  }));
}

function save() {
  const name = state.name, body = payload();
  $("status").textContent = "saving…"; $("status").className = "";
  state.saving = state.saving.then(async () => {
    try {
      const r = await api("/api/labels/" + encodeURIComponent(name), {
        method: "PUT", headers: { "Content-Type": "application/json" },
        body: JSON.stringify({ bicycles: body, revision: state.revision }),
      });
      const saved = await r.json();
      if (name === state.name) state.revision = saved.revision;
      const entry = state.images.find(im => im.file_name === name);
      entry.bicycles = saved.bicycles.length;
      entry.keypoints = saved.bicycles.reduce((n, b) => n + b.keypoints.filter(k => k[2] > 0).length, 0);
      listImages();
      $("status").textContent = "saved " + new Date().toLocaleTimeString(); $("status").className = "saved";
      document.body.dataset.saved = String(Number(document.body.dataset.saved || 0) + 1);
      showError(null);
    } catch (e) {
      $("status").textContent = "NOT saved"; $("status").className = "error";
      showError(e);
    }
  });
}

// Every change: remember the state before it (undo), apply it, redraw, save.
function change(fn) {
  state.undo.push(JSON.stringify({ bicycles: state.bicycles, cur: state.cur }));
  fn();
  refresh();
  save();
}

function undo() {
  const last = state.undo.pop();
  if (!last) return;
  const s = JSON.parse(last);
  state.bicycles = s.bicycles; state.cur = s.cur;
  refresh();
  save();
}

// --- the panels -----------------------------------------------------------------------------------
function listImages() {
  $("images").replaceChildren(...state.images.map((im, i) => {
    const li = document.createElement("li");
    li.className = (i === state.index ? "here " : "") + (im.keypoints > 0 ? "done" : "");
    li.innerHTML = "<span></span><span class=count></span>";
    li.children[0].textContent = im.file_name;
    li.children[1].textContent = im.bicycles ? `${im.bicycles} · ${im.keypoints} kp` : "—";
    li.onclick = () => openImage(i);
    return li;
  }));
}

function refresh() {
  const sel = $("bicycle");
  sel.replaceChildren(...state.bicycles.map((b, i) => new Option(`bicycle ${i + 1}`, i)));
  sel.value = state.cur;
  const kp = bike().keypoints;
  $("kps").replaceChildren(...state.info.keypoints.map((name, k) => {
    const li = document.createElement("li");
    li.className = k === state.kp ? "here" : "";
    li.innerHTML = "<span class=dot></span><span></span><span class=vis></span>";
    li.children[0].style.borderColor = KP_COLOURS[k];
    if (kp[k][2] === 2) li.children[0].style.background = KP_COLOURS[k];
    li.children[1].textContent = `${k} ${name}`;
    li.children[2].textContent = ["not labelled", "occluded", "visible"][kp[k][2]];
    li.onclick = () => { state.kp = k; setMode("kp"); };
    return li;
  }));
  for (const m of ["bicycle", "cyclist", "kp"]) $("mode-" + m).classList.toggle("on", state.mode === m);
  const b = bike();
  $("hint").textContent = !b.bbox_bicycle && !b.bbox_cyclist ? "Drag the bicycle's box (b); the cyclist box (c) too when there is a rider."
    : state.mode === "kp" ? `Click ${state.kp} ${state.info.keypoints[state.kp]}.` : "Drag the box.";
  view.draw();
}

function setMode(m) { state.mode = m; refresh(); }

// --- the image ------------------------------------------------------------------------------------
async function openImage(i) {
  if (i < 0 || i >= state.images.length) return;
  await state.saving;
  const name = state.images[i].file_name;
  try {
    const doc = await (await api("/api/labels/" + encodeURIComponent(name))).json();
    state.index = i; state.name = name; state.width = doc.width; state.height = doc.height;
    state.revision = doc.revision; state.undo = []; state.cur = 0; state.kp = 0;
    state.bicycles = doc.bicycles.map(b => ({
      bbox_bicycle: b.bbox_bicycle,
      bbox_cyclist: b.bbox_bicycle && b.bbox.every((t, j) => t === b.bbox_bicycle[j]) ? null : b.bbox,
      keypoints: b.keypoints.map(k => [k[0], k[1], Math.round(k[2])]),
    }));
    if (!state.bicycles.length) state.bicycles.push(emptyBicycle());
    state.mode = bike().bbox_bicycle || bike().bbox_cyclist ? "kp" : "bicycle";
    history.replaceState(null, "", "#" + encodeURIComponent(name));
    await view.load("/api/images/" + encodeURIComponent(name) + "?r=" + Date.now());
    listImages();
    refresh();
    showError(null);
    $("status").textContent = "";
    document.body.dataset.image = name;  // shown and ready for input
  } catch (e) { showError(e); }
}

async function suggest() {
  const b = bike();
  const box = b.bbox_cyclist || b.bbox_bicycle;
  if (!box) { showError("Draw a box first: the model needs it."); return; }
  try {
    const p = await (await api(`/api/suggest/${encodeURIComponent(state.name)}?box=${box.join(",")}`)).json();
    change(() => {
      b.keypoints = p.keypoints_2d.map(([u, v]) =>
        u >= 0 && v >= 0 && u <= state.width && v <= state.height ? [Math.round(u * 10) / 10, Math.round(v * 10) / 10, 2] : [0, 0, 0]);
    });
  } catch (e) { showError(e); }
}

// --- mouse ----------------------------------------------------------------------------------------
boxDragging(view, box => change(() => {
  if (state.mode === "bicycle") bike().bbox_bicycle = box; else bike().bbox_cyclist = box;
  if (state.mode === "bicycle") state.mode = "kp";
}), () => state.mode !== "kp");

view.canvas.addEventListener("pointerdown", ev => {
  if (ev.button !== 0 || state.mode !== "kp") return;
  ev.preventDefault();
  const b = bike();
  if (!b.bbox_bicycle && !b.bbox_cyclist) { showError("Draw the bicycle's box first (b)."); return; }
  const [u, v] = view.toImage(ev);
  const s = view.scale;
  const near = b.keypoints.findIndex(([ku, kv, vis]) => vis > 0 && Math.hypot(ku - u, kv - v) * s < 8);
  state.undo.push(JSON.stringify({ bicycles: state.bicycles, cur: state.cur }));
  if (near >= 0) {
    state.kp = near;  // drag an existing keypoint
  } else {
    const occluded = ev.shiftKey || document.querySelector("input[name=vis]:checked").value === "1";
    b.keypoints[state.kp] = [Math.round(u * 10) / 10, Math.round(v * 10) / 10, occluded ? 1 : 2];
  }
  state.drag = { k: state.kp, placed: near < 0, moved: near < 0 };
  refresh();
});
window.addEventListener("pointermove", ev => {
  if (!state.drag) return;
  const [u, v] = view.toImage(ev);
  const kp = bike().keypoints[state.drag.k];
  kp[0] = Math.round(u * 10) / 10; kp[1] = Math.round(v * 10) / 10;
  state.drag.moved = true;
  view.draw();
});
window.addEventListener("pointerup", () => {
  if (!state.drag) return;
  const { placed, moved } = state.drag;
  state.drag = null;
  if (!moved) { state.undo.pop(); refresh(); return; }  // a click on a keypoint only selects it
  if (placed) state.kp = Math.min(state.kp + 1, N - 1);  // on to the next keypoint in SPEC order
  refresh();
  save();
});
view.canvas.addEventListener("wheel", ev => {
  if (!ev.ctrlKey) return;
  ev.preventDefault();
  view.setZoom(view.zoom * (ev.deltaY < 0 ? 1.25 : 0.8));
});

// --- buttons and keys -----------------------------------------------------------------------------
function setVisibility(vis) {
  const kp = bike().keypoints[state.kp];
  if (vis > 0 && kp[2] === 0) { showError("Place the keypoint first (click), then change its visibility."); return; }
  change(() => { bike().keypoints[state.kp] = vis === 0 ? [0, 0, 0] : [kp[0], kp[1], vis]; });
}

$("mode-bicycle").onclick = () => setMode("bicycle");
$("mode-cyclist").onclick = () => setMode("cyclist");
$("mode-kp").onclick = () => setMode("kp");
$("suggest").onclick = suggest;
$("undo").onclick = undo;
$("zoom-in").onclick = () => view.setZoom(view.zoom * 1.5);
$("zoom-out").onclick = () => view.setZoom(view.zoom / 1.5);
$("zoom-fit").onclick = () => view.setZoom(1);
$("bicycle").onchange = () => { state.cur = Number($("bicycle").value); state.kp = 0; refresh(); };
$("add-bicycle").onclick = () => {
  state.bicycles.push(emptyBicycle()); state.cur = state.bicycles.length - 1; state.kp = 0; setMode("bicycle");
};
$("remove-bicycle").onclick = () => change(() => {
  state.bicycles.splice(state.cur, 1);
  if (!state.bicycles.length) state.bicycles.push(emptyBicycle());
  state.cur = Math.min(state.cur, state.bicycles.length - 1);
});

window.addEventListener("keydown", ev => {
  if (ev.target.tagName === "INPUT" || ev.target.tagName === "SELECT" || !state.name) return;
  const keys = {
    b: () => setMode("bicycle"), c: () => setMode("cyclist"), k: () => setMode("kp"),
    v: () => setVisibility(2), o: () => setVisibility(1), x: () => setVisibility(0), Delete: () => setVisibility(0),
    "[": () => { state.kp = Math.max(0, state.kp - 1); refresh(); },
    "]": () => { state.kp = Math.min(N - 1, state.kp + 1); refresh(); },
    s: suggest, z: undo, a: () => $("add-bicycle").click(),
    "+": () => view.setZoom(view.zoom * 1.5), "=": () => view.setZoom(view.zoom * 1.5),
    "-": () => view.setZoom(view.zoom / 1.5), 0: () => view.setZoom(1),
    n: () => openImage(state.index + 1), PageDown: () => openImage(state.index + 1),
    p: () => openImage(state.index - 1), PageUp: () => openImage(state.index - 1),
  };
  const fn = ev.ctrlKey && ev.key === "z" ? undo : !ev.ctrlKey && !ev.metaKey && !ev.altKey ? keys[ev.key] : null;
  if (fn) { ev.preventDefault(); fn(); }
});
window.addEventListener("resize", () => view.fitStage());

(async () => {
  try {
    state.info = await (await api("/api/info")).json();
    const listing = await (await api("/api/labels")).json();
    $("folder").textContent = listing.annotations;
    state.images = listing.images;
    listImages();
    if (!state.images.length) { showError(`No photos in ${listing.folder}.`); return; }
    const wanted = decodeURIComponent(location.hash.slice(1));
    await openImage(Math.max(0, state.images.findIndex(im => im.file_name === wanted)));
  } catch (e) { showError(e); }
})();
