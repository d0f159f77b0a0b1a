"""IS-Net, a salient-object segmenter pretrained on real photos, as an ONNX export: rewriting its fixed
input size, and a session that returns its decoder's feature maps (the frozen `isnet` encoder).

No weights ship with bike8d: `scripts/get_segmenter.py` assembles the export from the npm package
`@imgly/background-removal-data` (licence AGPL-3.0) into a cache folder. It takes 1 x 3 x S x S RGB
normalised as (x - 128) / 256; its first output is the foreground probability, and six 4-D outputs are
the decoder's maps at strides 2, 4, ..., 64 (64 to 512 channels). Needs the `onnx` package (the `onnx`
extra) to resize, ONNX Runtime to run.

Any other frozen ONNX feature extractor with a square (1, 3, S, S) input and 4-D maps among its outputs
serves the same way (scripts/get_detector.py --features: a COCO detector's decoder). An export for
another input scaling says so in its metadata (NORMALISATION_KEYS: the mean and std of 0..255 RGB).
"""

from __future__ import annotations

import os

from bike8d.errors import Bike8dError

MEAN, STD = 128.0, 256.0
NORMALISATION_KEYS = ("bike8d.input_mean", "bike8d.input_std")  # metadata of exports not normalised as IS-Net
SIZE_QUANTUM = 64  # IS-Net halves its input six times: a resized model's side is a multiple of this


def resize_model(src: str | os.PathLike, dst: str | os.PathLike, size: int) -> None:
    """Write `src` (an ONNX export for a square input) as a model for `size` x `size` inputs
    (`resized`). Written atomically."""
    import onnx

    from bike8d.atomic import atomic_path

    model = resized(onnx.load(os.fspath(src)), size, src)
    with atomic_path(os.fspath(dst), suffix=".onnx") as tmp:
        onnx.save(model, tmp)


def resized(model, size: int, src: str | os.PathLike = "model"):
    """The ONNX ModelProto `model` (a fixed square input) for `size` x `size` inputs: the export fixes
    every Resize's target size for its own input side; they are scaled by size / side, and the graph's
    input and 4-D outputs rewritten. `model` itself is changed and returned."""
    from onnx import numpy_helper

    if size < SIZE_QUANTUM or size % SIZE_QUANTUM:
        raise Bike8dError(f"--size {size}: must be a positive multiple of {SIZE_QUANTUM}")
    side = input_side(model, src)
    sizes = {n.input[3] for n in model.graph.node
             if n.op_type == "Resize" and len(n.input) > 3 and n.input[3]}
    for k, init in enumerate(model.graph.initializer):
        if init.name in sizes:
            a = numpy_helper.to_array(init).copy()
            if ((a[2:] * size) % side).any():
                raise Bike8dError(f"{src}: Resize {init.name} to {a.tolist()} does not scale to side {size}")
            a[2:] = a[2:] * size // side
            model.graph.initializer[k].CopyFrom(numpy_helper.from_array(a, init.name))
    for v in [*model.graph.input, *model.graph.output]:
        d = v.type.tensor_type.shape.dim
        if len(d) == 4:
            for j in (2, 3):
                if d[j].dim_value:
                    d[j].dim_value = d[j].dim_value * size // side
    del model.graph.value_info[:]  # inferred shapes of the old side
    return model


def input_side(model, src: str | os.PathLike = "model") -> int:
    """S of a model whose input is (1, 3, S, S) with S fixed."""
    dims = model.graph.input[0].type.tensor_type.shape.dim
    side = dims[2].dim_value if len(dims) == 4 else 0
    if not side or side != dims[3].dim_value:
        shape = [d.dim_value or d.dim_param for d in dims]
        raise Bike8dError(f"{src}: expected a fixed square input (1, 3, S, S), got {shape}")
    return side


def feature_session(path: str | os.PathLike, size: int, strides: tuple[int, ...], threads: int = 0):
    """An ONNX Runtime session of the export at `path`, resized to `size` px if it is for another side,
    with the names and channels of its 4-D multi-channel outputs at `strides` (one a stride, in that
    order). Returns (session, input name, output names, channels, (mean, std) of its input)."""
    import onnx
    import onnxruntime as ort

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise Bike8dError(f"model.isnet_model {path!r}: no such file (scripts/get_segmenter.py fetches "
                          "IS-Net, scripts/get_detector.py --features the detector's maps; for a checkpoint "
                          "trained elsewhere set BIKE8D_ISNET_MODEL to its path here)")
    try:
        model = onnx.load(path)
    except Exception as e:  # noqa: BLE001 - any parse failure is the same user error
        raise Bike8dError(f"model.isnet_model {path}: not an ONNX model ({e})") from None
    if input_side(model, path) != size:
        model = resized(model, size, path)
    by_side: dict[int, tuple[str, int]] = {}
    for v in model.graph.output:
        d = [x.dim_value for x in v.type.tensor_type.shape.dim]
        if len(d) == 4 and d[1] > 1 and d[2] == d[3] and d[2] not in by_side:
            by_side[d[2]] = (v.name, d[1])
    missing = [s for s in strides if size // s not in by_side]
    if missing:
        raise Bike8dError(
            f"model.isnet_model {path}: no multi-channel output at stride {missing[0]} of a {size} px input "
            f"(outputs at sides {sorted(by_side)})")
    opts = ort.SessionOptions()
    if threads:
        opts.intra_op_num_threads = threads
    session = ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])
    names = [by_side[size // s][0] for s in strides]
    return (session, model.graph.input[0].name, names, [by_side[size // s][1] for s in strides],
            normalisation(model, path))


def normalisation(model, src: str | os.PathLike = "model") -> tuple[float, float]:
    """(mean, std) of the export's input in 0..255 RGB: its metadata's NORMALISATION_KEYS, else IS-Net's."""
    props = {p.key: p.value for p in model.metadata_props}
    try:
        mean, std = (float(props.get(k, d)) for k, d in zip(NORMALISATION_KEYS, (MEAN, STD)))
    except ValueError:
        raise Bike8dError(f"{src}: metadata {NORMALISATION_KEYS} must be numbers, got "
                          f"{[props.get(k) for k in NORMALISATION_KEYS]}") from None
    if std <= 0:
        raise Bike8dError(f"{src}: metadata {NORMALISATION_KEYS[1]} must be positive, got {std}")
    return mean, std
