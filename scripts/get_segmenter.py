"""Assemble the IS-Net segmenter (ONNX) from the npm package @imgly/background-removal-data.

    python scripts/get_segmenter.py [--variant small|medium] [--out ~/.cache/bike8d/segmenter] [--size 512]

Runs `npm pack` (npm reaches its registry where pip reaches PyPI), reads `dist/resources.json`, joins
the model's chunk files in order (each checked against its sha256 name) and writes
OUT/isnet-<variant>.onnx atomically, with the package's licence beside it. The licence is AGPL-3.0:
the file is fetched by each user and never committed to bike8d. With --size S (a multiple of 64 below
the export's 1024) it also writes OUT/isnet-<variant>-S.onnx, the same network for S x S inputs
(bike8d.model.isnet.resize_model; needs the `onnx` package): at 512 about 4x faster. Prints the
path for --segmenter.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import sys
import tempfile

from bike8d.errors import Bike8dError
from bike8d.photos.npm import npm_pack, unpack

PACKAGE = "@imgly/background-removal-data@1.4.5"
VARIANTS = ("small", "medium")  # 44 MB (quantised) / 88 MB


def assemble(dist: str, variant: str, out_path: str) -> None:
    with open(os.path.join(dist, "resources.json")) as f:
        entry = json.load(f).get(f"/models/{variant}")
    if entry is None:
        raise SystemExit(f"{dist}/resources.json: no /models/{variant}")
    tmp = out_path + ".tmp"
    with open(tmp, "wb") as out:
        for chunk in entry["chunks"]:
            with open(os.path.join(dist, chunk["hash"]), "rb") as f:
                data = f.read()
            if hashlib.sha256(data).hexdigest() != chunk["hash"]:
                raise SystemExit(f"chunk {chunk['hash']}: its content does not match its sha256 name")
            out.write(data)
    if os.path.getsize(tmp) != entry["size"]:
        raise SystemExit(f"/models/{variant}: {os.path.getsize(tmp)} bytes assembled, {entry['size']} listed")
    os.replace(tmp, out_path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", choices=VARIANTS, default="small")
    ap.add_argument("--out", default=os.path.expanduser("~/.cache/bike8d/segmenter"))
    ap.add_argument("--package", default=None, help="an already downloaded .tgz of the npm package")
    ap.add_argument("--size", type=int, default=None,
                    help="also write the model for this input side (a multiple of 64; 512 is ~4x faster)")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    target = os.path.join(a.out, f"isnet-{a.variant}.onnx")
    with tempfile.TemporaryDirectory() as d:
        try:
            package = unpack(a.package or npm_pack(PACKAGE, d), d)
        except Bike8dError as e:
            raise SystemExit(str(e)) from None
        assemble(os.path.join(package, "dist"), a.variant, target)
        shutil.copy(os.path.join(package, "LICENSE.md"), os.path.join(a.out, "LICENSE-isnet.md"))
    if a.size:
        from bike8d.model.isnet import resize_model

        resized = os.path.join(a.out, f"isnet-{a.variant}-{a.size}.onnx")
        resize_model(target, resized, a.size)
        target = resized
    print(f"wrote {target} (licence AGPL-3.0: {os.path.join(a.out, 'LICENSE-isnet.md')}); "
          f"use it with --segmenter {target}", file=sys.stderr)
    print(target)


if __name__ == "__main__":
    main()
