// The Try page: a photo in, a box drawn (or picked), the prediction's picture and numbers out.
"use strict";

const $ = id => document.getElementById(id);
const state = { file: null, name: "", box: null, suggested: [], preds: null, info: null, seq: 0 };
const view = new ImageView($("stage"), (ctx, s) => {
  for (const b of state.suggested) strokeBox(ctx, s, b, "#9aa4b0", true);
  strokeBox(ctx, s, state.box, "#ff4628", false);
  strokeBox(ctx, s, view.dragBox, "#ffd43b", true);
});
boxDragging(view, box => { state.box = box; predict(); });
window.bike8d = { view, state };

const PARAMS = [["theta_y", "body yaw θy", "°"], ["theta_s", "steering θs", "°"], ["theta_p", "pedal crank θp", "°"],
  ["theta_x", "θx", "°"], ["theta_z", "θz", "°"], ["t_x", "tx", " m"], ["t_y", "ty", " m"], ["t_z", "tz", " m"]];

function showError(e) { $("error").textContent = e ? String(e.message || e) : ""; }

async function setPhoto(file, name, boxes) {
  state.file = file; state.name = name; state.box = null; state.preds = null; state.suggested = boxes || [];
  $("picture").removeAttribute("src");
  $("numbers").replaceChildren();
  $("download").disabled = true;
  $("result-info").textContent = "Draw a box on the photo.";
  document.body.dataset.ready = "";
  showError(null);
  await view.load(URL.createObjectURL(file));
  if (state.info && state.info.detector) {
    const form = new FormData();
    form.append("image", file, name);
    form.append("box_kind", $("box-kind").value);
    try {
      state.suggested = (await (await api("/api/detect", { method: "POST", body: form })).json()).map(d => d.bbox);
    } catch (e) { showError(e); }
  }
  listBoxes();
  view.draw();
  if (state.suggested.length === 1) { state.box = state.suggested[0]; predict(); }
}

function listBoxes() {
  const div = $("boxes");
  div.replaceChildren();
  state.suggested.forEach((b, i) => {
    const btn = document.createElement("button");
    btn.textContent = `box ${i + 1}: ${b.map(Math.round).join(", ")}`;
    btn.onclick = () => { state.box = b; predict(); };
    div.append(btn);
  });
}

function cameraFields(form) {
  const mode = document.querySelector("input[name=camera]:checked").value;
  if (mode === "fov") form.append("fov", $("fov").value);
  if (mode === "intrinsics") form.append("intrinsics", $("intrinsics").value);
}

async function predict() {
  if (!state.file || !state.box) return;
  const seq = ++state.seq;
  const form = new FormData();
  form.append("image", state.file, state.name);
  form.append("box", state.box.join(","));
  form.append("box_kind", $("box-kind").value);
  cameraFields(form);
  showError(null);
  view.draw();
  $("result-info").textContent = "Predicting…";
  const t0 = performance.now();
  try {
    const [r, pic] = await Promise.all([api("/api/predict", { method: "POST", body: form }),
                                        api("/api/picture", { method: "POST", body: form })]);
    const preds = await r.json();
    const blob = await pic.blob();
    if (seq !== state.seq) return;  // a newer box was drawn meanwhile
    state.preds = preds;
    $("picture").src = URL.createObjectURL(blob);
    await $("picture").decode();
    showNumbers(preds[0], r.headers, performance.now() - t0);
    $("download").disabled = false;
    document.body.dataset.ready = "1";
  } catch (e) {
    if (seq === state.seq) { showError(e); $("result-info").textContent = "No prediction."; }
  }
}

function showNumbers(p, headers, ms) {
  const rows = [["heading", p.heading_deg.toFixed(1) + "°"]];
  for (const [k, label, unit] of PARAMS) rows.push([label, p.pose8d[k].toFixed(unit === "°" ? 1 : 2) + unit]);
  rows.push(["box", p.bbox.map(Math.round).join(", ") + " (" + p.box_kind + ")"]);
  $("numbers").replaceChildren(...rows.map(([a, b]) => {
    const tr = document.createElement("tr");
    tr.innerHTML = "<td></td><td></td>";
    tr.cells[0].textContent = a; tr.cells[1].textContent = b;
    return tr;
  }));
  const K = JSON.parse(headers.get("X-Camera-K"));
  $("result-info").textContent = `${headers.get("X-Image-Size")} px, camera from ${headers.get("X-Camera-Source")} ` +
    `(fx ${Math.round(K[0][0])} px), ${Math.round(ms)} ms. World frame: camera at (0, -0.75, -12), Y down.`;
}

$("download").onclick = () => {
  const blob = new Blob([JSON.stringify(state.preds, null, 1)], { type: "application/json" });
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = state.name.replace(/\.[^.]*$/, "") + ".predictions.json";
  a.click();
};

$("file").onchange = () => { const f = $("file").files[0]; if (f) setPhoto(f, f.name); };
const drop = $("drop");
drop.ondragover = ev => { ev.preventDefault(); drop.classList.add("over"); };
drop.ondragleave = () => drop.classList.remove("over");
drop.ondrop = ev => {
  ev.preventDefault(); drop.classList.remove("over");
  const f = ev.dataTransfer.files[0];
  if (f) setPhoto(f, f.name);
};
$("box-kind").onchange = predict;
for (const el of document.querySelectorAll("input[name=camera], #fov, #intrinsics")) el.onchange = predict;
window.addEventListener("resize", () => view.fitStage());

(async () => {
  try {
    state.info = await (await api("/api/info")).json();
    $("model").textContent = "model: " + (state.info.model || "?").split("/").pop();
    if (state.info.detector) $("detector-hint").textContent = ", or pick one of the detector's boxes";
    const examples = await (await api("/api/examples")).json();
    for (const ex of examples) {
      const o = document.createElement("option");
      o.value = ex.name; o.textContent = ex.name;
      $("examples").append(o);
    }
    $("examples").onchange = async () => {
      const ex = examples.find(e => e.name === $("examples").value);
      if (!ex) return;
      const blob = await (await api(ex.url)).blob();
      await setPhoto(blob, ex.name, ex.boxes);
    };
  } catch (e) { showError(e); }
})();
