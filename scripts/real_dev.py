#!/usr/bin/env python3
"""Build the real-photo dev set (benchmarks/real_dev/) as a SPEC §5 dataset folder in a cache.

    python scripts/real_dev.py [--out ~/.cache/bike8d/real_dev] [--images DIR ...] [--merge LABELS.json ...]
        [--merge-second SECOND.json ...]
    python scripts/real_dev.py --from DEV --out SUBSET [--only PREFIX ...] [--drop PREFIX ...]
        [--split-as train|val]

`benchmarks/real_dev/labels.json` is the source of truth: per photo its source (repository, path, commit,
licence, author), the scale it was stored at, and per bicycle the boxes, view, coarse heading and the
11 keypoints placed by eye. Photos whose licence allows it are committed in `benchmarks/real_dev/images/`;
the others are looked for in the `--images` folders (a local copy) and else fetched from their source
URL (raw.githubusercontent.com at the recorded commit, resized by the recorded scale). Every stored file
is checked against its recorded sha256, so a photo that differs from the labelled one is refused.

Writes OUT/annotations.json (SPEC §5: `bbox` = bicycle and rider, `bbox_bicycle`, plus the fields
`view`, `heading_deg`, `rider`, `bike_type` of each annotation and `source`, `licence` of each image;
where labels.json has a bicycle's independent second labelling, `keypoints_second`, `heading_deg_second`
and `view_second`)
and OUT/<file_name> for every photo found; says which are missing. `--merge FILE...` first adds a
labeller's photos (same layout as labels.json, without sha256) to labels.json, replacing photos of the
same file name and recording each photo's sha256 from its image file; `--merge-second FILE...` adds a
second labeller's independent points, view and heading to bicycles already labelled (their `second`;
benchmarks/label_agreement.py compares the two).

`--from DEV` builds no set: it writes a part of a built one (the photos whose file names start with a
prefix of `--only`, and with none of `--drop`; `--split-as` relabels every annotation's split) to `--out`,
its photos linked beside it: the tuning photos, or a training set without them
(benchmarks/real_dev/README.md, "Parts").
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import os
import shutil
import sys
import urllib.parse
import urllib.request
from pathlib import Path

from bike8d.atomic import write_bytes_atomic, write_json_atomic, write_text_atomic
from bike8d.data.coco import ANNOTATIONS, CATEGORY
from bike8d.kinematics.keypoints import NAMES

ROOT = Path(__file__).resolve().parent.parent / "benchmarks" / "real_dev"
LABELS = ROOT / "labels.json"
VIEWS = ("side", "three_quarter", "front", "rear")


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def find(name: str, dirs: list[Path]) -> Path | None:
    for d in [ROOT / "images", *dirs]:
        if (d / name).is_file():
            return d / name
    return None


def merge(parts: list[Path], dirs: list[Path]) -> None:
    photos = json.loads(LABELS.read_text()) if LABELS.is_file() else []
    new = []
    for part in parts:
        for p in json.loads(part.read_text()):
            f = find(p["file_name"], dirs)
            if f is None:
                sys.exit(f"{part}: {p['file_name']}: no such image in {ROOT / 'images'} or {dirs}")
            p["sha256"] = sha256(f)
            for i, b in enumerate(p["bicycles"]):  # SPEC §3's order, whatever order the labeller wrote
                if set(b["keypoints"]) != set(NAMES):
                    sys.exit(f"{part}: {p['file_name']} bicycle {i}: keypoints must name {list(NAMES)}")
                b["keypoints"] = {n: b["keypoints"][n] for n in NAMES}
            new.append(p)
    names = {p["file_name"] for p in new}
    photos = [p for p in photos if p["file_name"] not in names] + new
    seen = {}
    for p in photos:
        if p["sha256"] in seen:
            sys.exit(f"{p['file_name']} is the same photo as {seen[p['sha256']]}")
        seen[p["sha256"]] = p["file_name"]
    write_text_atomic(LABELS, json.dumps(photos, indent=1) + "\n")
    print(f"{LABELS}: {len(photos)} photos, {sum(len(p['bicycles']) for p in photos)} bicycles")


def merge_second(parts: list[Path]) -> None:
    """Add independent second labellings to labels.json's bicycles: each part a list of {file_name,
    bicycles: [{index (the bicycle's place in the photo's list), view, heading_deg, keypoints}]}."""
    photos = json.loads(LABELS.read_text())
    by_name = {p["file_name"]: p for p in photos}
    n = 0
    for part in parts:
        for entry in json.loads(part.read_text()):
            photo = by_name.get(entry["file_name"])
            if photo is None:
                sys.exit(f"{part}: {entry['file_name']}: no such photo in {LABELS}")
            for b in entry["bicycles"]:
                i = b["index"]
                if not 0 <= i < len(photo["bicycles"]):
                    sys.exit(f"{part}: {entry['file_name']}: bicycle index {i} out of range "
                             f"(the photo has {len(photo['bicycles'])})")
                if list(b["keypoints"]) != list(NAMES):
                    sys.exit(f"{part}: {entry['file_name']} bicycle {i}: keypoints must name {list(NAMES)}")
                if b["view"] not in VIEWS or not -180 <= b["heading_deg"] <= 180:
                    sys.exit(f"{part}: {entry['file_name']} bicycle {i}: view {b['view']!r} / heading "
                             f"{b['heading_deg']} (views {VIEWS}, heading in [-180, 180])")
                photo["bicycles"][i]["second"] = {k: b[k] for k in ("view", "heading_deg", "keypoints")}
                n += 1
    write_text_atomic(LABELS, json.dumps(photos, indent=1) + "\n")
    print(f"{LABELS}: {n} second labellings added")


def stored(data: bytes, p: dict) -> bytes:
    """The bytes of the photo as it was labelled, from its source file's bytes `data`.

    Labelled copies were stored three ways: the source file itself (most JPEGs at scale 1), the source
    decoded, EXIF-rotated, resized by the recorded scale and saved as JPEG q90, or that saved once more.
    The one whose sha256 is the label's is returned; when none is (another JPEG encoder), the q90 copy,
    which has the labelled photo's pixel grid. A photo not yet labelled (no sha256: LABELLING.md) is
    stored as its source file when that is a JPEG at scale 1, else as the q90 copy."""
    from PIL import Image, ImageOps

    def q90(raw: bytes) -> bytes:
        im = ImageOps.exif_transpose(Image.open(io.BytesIO(raw))).convert("RGB")
        if p.get("scale", 1.0) != 1.0:
            im = im.resize((p["width"], p["height"]), Image.LANCZOS)
        buf = io.BytesIO()
        im.save(buf, format="JPEG", quality=90)
        return buf.getvalue()

    if "sha256" not in p:
        return data if p.get("scale", 1.0) == 1.0 and data[:3] == b"\xff\xd8\xff" else q90(data)
    once = q90(data)
    for candidate in (data, once, q90(once)):
        if hashlib.sha256(candidate).hexdigest() == p["sha256"]:
            return candidate
    return once


def raw_url(p: dict) -> str:
    """The photo's source file at its pinned commit, its path quoted (some hold spaces)."""
    s = p["source"]
    return f"https://raw.githubusercontent.com/{s['repo']}/{s['commit']}/{urllib.parse.quote(s['path'])}"


def fetch(p: dict, dest: Path) -> bool:
    """The photo from its source URL, stored the way it was labelled (`stored`). False when offline."""
    try:
        data = urllib.request.urlopen(raw_url(p), timeout=30).read()
    except OSError:
        return False
    write_bytes_atomic(dest, stored(data, p))
    return True


def flat_keypoints(named: dict) -> list:
    """SPEC §5's flat [u, v, vis] * 11 from a labels.json {name: [u, v, vis]} (unplaced: zeros)."""
    return [v for n in NAMES for v in (named[n] if named[n][2] else [0, 0, 0])]


def coco(photos: list[dict], present: set[str]) -> dict:
    images, anns = [], []
    for i, p in enumerate(photos, 1):
        if p["file_name"] not in present:
            continue
        src = p["source"]
        images.append(
            {
                "id": i,
                "file_name": p["file_name"],
                "width": p["width"],
                "height": p["height"],
                "source": src["url"],
                "licence": src["licence"],
                "author": src.get("author"),
                "scene": p.get("scene"),
            }
        )
        for b in p["bicycles"]:
            kp = flat_keypoints(b["keypoints"])
            box = b["bbox_cyclist"] if b.get("bbox_cyclist") else b["bbox_bicycle"]
            second = b.get("second")  # an independent second labelling (held-out part)
            extra = {} if not second else {
                "keypoints_second": flat_keypoints(second["keypoints"]),
                "heading_deg_second": second["heading_deg"],
                "view_second": second["view"],
            }
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": i,
                    "category_id": 1,
                    "bbox": box,
                    "bbox_bicycle": b["bbox_bicycle"],
                    "area": box[2] * box[3],
                    "iscrowd": 0,
                    "num_keypoints": sum(1 for n in NAMES if b["keypoints"][n][2] > 0),
                    "keypoints": kp,
                    "view": b["view"],
                    "heading_deg": b["heading_deg"],
                    "rider": b["rider"],
                    "bike_type": b.get("bike_type"),
                    "split": p.get("split", "val"),
                    **extra,
                }
            )
    return {
        "info": {"description": "bike8d real-photo dev set (labelled by eye)"},
        "images": images,
        "annotations": anns,
        "categories": [CATEGORY],
    }


def subset(src: Path, out: Path, only: list[str], drop: list[str], split_as: str | None) -> dict:
    """The photos of the built dev set `src` whose file names start with a prefix of `only` (any, when
    empty) and with none of `drop`, written to `out` as a dataset folder (annotations.json, the photos
    hard-linked or copied); `split_as` ("train", "val") replaces every annotation's split. -> the document."""
    path = src / ANNOTATIONS
    if not path.is_file():
        sys.exit(f"--from {src}: no {ANNOTATIONS} (build the dev set first: scripts/real_dev.py --out {src})")
    if out.resolve() == src.resolve():
        sys.exit(f"--out {out}: the same folder as --from; a part needs a folder of its own")
    doc = json.loads(path.read_text())
    keep = [im for im in doc["images"] if (not only or im["file_name"].startswith(tuple(only)))
            and not im["file_name"].startswith(tuple(drop))]
    if not keep:
        sys.exit(f"{path}: no photo starts with {only or 'anything'} without {drop}")
    ids = {im["id"] for im in keep}
    anns = [a if split_as is None else {**a, "split": split_as}
            for a in doc["annotations"] if a["image_id"] in ids]
    out.mkdir(parents=True, exist_ok=True)
    for im in keep:
        dest = out / im["file_name"]
        if not dest.is_file() or sha256(dest) != sha256(src / im["file_name"]):
            dest.unlink(missing_ok=True)
            try:
                os.link(src / im["file_name"], dest)
            except OSError:  # another file system
                shutil.copyfile(src / im["file_name"], dest)
    part = {**doc, "images": keep, "annotations": anns}
    write_json_atomic(out / ANNOTATIONS, part)
    return part


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.expanduser("~/.cache/bike8d/real_dev"))
    ap.add_argument("--images", action="append", default=[], help="folder with local copies of the photos")
    ap.add_argument(
        "--merge",
        nargs="+",
        type=Path,
        default=[],
        metavar="FILE",
        help="add these labelling files to labels.json first",
    )
    ap.add_argument(
        "--merge-second",
        nargs="+",
        type=Path,
        default=[],
        metavar="FILE",
        help="add these independent second labellings of labelled bicycles to labels.json first",
    )
    ap.add_argument("--no-fetch", action="store_true", help="never download")
    ap.add_argument("--from", dest="source", type=Path, metavar="DEV",
                    help="write a part of this built dev set to --out instead of building one")
    ap.add_argument("--only", nargs="+", default=[], metavar="PREFIX",
                    help="with --from: only the photos whose file names start with one of these")
    ap.add_argument("--drop", nargs="+", default=[], metavar="PREFIX",
                    help="with --from: leave out the photos whose file names start with one of these")
    ap.add_argument("--split-as", choices=("train", "val"), help="with --from: every annotation's split")
    args = ap.parse_args()
    if args.source is not None:
        part = subset(args.source, Path(args.out), args.only, args.drop, args.split_as)
        splits = {s: sum(a.get("split") == s for a in part["annotations"]) for s in ("train", "val")}
        print(f"{args.out}: {len(part['images'])} photos, {len(part['annotations'])} bicycles "
              f"(train {splits['train']}, val {splits['val']}) from {args.source}")
        return
    if args.only or args.drop or args.split_as:
        sys.exit("--only, --drop and --split-as choose a part of a built set: pass it as --from DEV")
    dirs = [Path(d) for d in args.images]
    if args.merge:
        merge(args.merge, dirs)
    if args.merge_second:
        merge_second(args.merge_second)
    photos = json.loads(LABELS.read_text())
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    present, missing = set(), []
    for p in photos:
        dest = out / p["file_name"]
        fetched = False
        if not (dest.is_file() and sha256(dest) == p["sha256"]):
            src = find(p["file_name"], dirs)
            if src is not None:
                shutil.copyfile(src, dest)
            elif args.no_fetch or not fetch(p, dest):
                missing.append(p["file_name"])
                continue
            else:
                fetched = True
        if sha256(dest) != p["sha256"]:
            from PIL import Image

            size = Image.open(dest).size
            if not fetched or size != (p["width"], p["height"]):
                dest.unlink()
                sys.exit(f"{p['file_name']}: sha256 differs from labels.json (not the labelled photo)")
            # re-encoded here from the source: another JPEG encoder gives other bytes, same pixels grid
            print(f"{p['file_name']}: fetched and re-encoded; bytes differ from the labelled copy")
        present.add(p["file_name"])
    doc = coco(photos, present)
    write_json_atomic(out / ANNOTATIONS, doc)
    n_b = len(doc["annotations"])
    print(
        f"{out}: {len(present)} of {len(photos)} photos, {n_b} bicycles"
        + (
            f"; missing (licence keeps them out of the repository, no local copy, offline): {missing}"
            if missing
            else ""
        )
    )


if __name__ == "__main__":
    main()
