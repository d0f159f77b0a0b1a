#!/usr/bin/env python3
"""Rebuild the bank of real background photos (benchmarks/backgrounds/manifest.json) in a cache folder.

    python scripts/backgrounds.py [--out ~/.cache/bike8d/backgrounds] [--from DIR ...] [--no-fetch]
                                  [--open-only] [--sheet SHEET.jpg] [--manifest MANIFEST.json]

The manifest is the source of truth: per photo its public repository, path and pinned commit, the
sha256 of the file at that commit, its licence and attribution, and scene tags. For each photo the
source file is taken from a `--from` folder (any file there whose sha256 matches, whatever its name)
or else downloaded from https://raw.githubusercontent.com/OWNER/REPO/COMMIT/PATH; its sha256 must
match the manifest or it is refused. It is then EXIF-rotated, converted to RGB, shrunk so its long
side is at most `max_side` (1024 px) and written as OUT/<name> (JPEG). OUT/bank.json records what was
built (licence, author, tags, the source sha256 and the written file's sha256), so a second run skips
photos already built and a partial run resumes. Every file is written atomically.

Offline, it builds what it has and names what is missing; the exit status is non-zero only when the
bank ends up empty. `--open-only` keeps to photos whose licence allows redistribution (public domain,
MIT, BSD, CC BY-SA); the others (Cityscapes, BDD100K) allow research use only and are never committed.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import logging
import os
import sys
import urllib.parse
import urllib.request
from pathlib import Path

from PIL import Image, ImageDraw, ImageOps

from bike8d.atomic import atomic_path, write_json_atomic

MANIFEST = Path(__file__).resolve().parent.parent / "benchmarks" / "backgrounds" / "manifest.json"
DEFAULT_OUT = os.path.expanduser("~/.cache/bike8d/backgrounds")
INDEX = "bank.json"  # in OUT: what was built, with licences and hashes
REQUIRED = ("name", "repo", "path", "commit", "sha256", "licence", "open", "tags")
TAGS = {"street", "road", "highway", "urban", "suburb", "country", "park", "plaza", "parking", "waterfront",
        "cobblestone", "tunnel", "indoor", "day", "overcast", "dusk", "night", "rain", "snow"}
HEX = set("0123456789abcdef")

log = logging.getLogger("backgrounds")


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _is_hex(s, n: int) -> bool:
    return isinstance(s, str) and len(s) == n and set(s) <= HEX


def check_manifest(doc: dict) -> list[dict]:
    """The manifest's photos, after checking every entry; ValueError naming the first bad one."""
    photos = doc.get("photos")
    if not isinstance(photos, list) or not photos:
        raise ValueError("manifest: expected a non-empty list under 'photos'")
    names, hashes = set(), set()
    for i, p in enumerate(photos):
        where = f"manifest photo {i} ({p.get('name', '?')})"
        missing = [k for k in REQUIRED if k not in p]
        if missing:
            raise ValueError(f"{where}: missing {missing}")
        if not _is_hex(p["commit"], 40):
            raise ValueError(f"{where}: commit must be 40 lowercase hex digits, got {p['commit']!r}")
        if not _is_hex(p["sha256"], 64):
            raise ValueError(f"{where}: sha256 must be 64 lowercase hex digits, got {p['sha256']!r}")
        if p["repo"].count("/") != 1 or not p["path"] or not str(p["licence"]).strip():
            raise ValueError(f"{where}: repo must be OWNER/NAME, path and licence non-empty")
        if not p["name"].endswith(".jpg") or "/" in p["name"]:
            raise ValueError(f"{where}: name must be a plain file name ending in .jpg")
        unknown = set(p["tags"]) - TAGS
        if not p["tags"] or unknown:
            raise ValueError(f"{where}: tags must be a non-empty subset of {sorted(TAGS)}, got {p['tags']}")
        if p["name"] in names or p["sha256"] in hashes:
            raise ValueError(f"{where}: duplicate name or sha256")
        names.add(p["name"])
        hashes.add(p["sha256"])
    return photos


def source_url(p: dict) -> str:
    return f"https://raw.githubusercontent.com/{p['repo']}/{p['commit']}/{urllib.parse.quote(p['path'])}"


def index_folders(dirs: list[Path]) -> dict[str, Path]:
    """sha256 -> file, for every file under the `--from` folders."""
    found: dict[str, Path] = {}
    for d in dirs:
        if not d.is_dir():
            log.warning("--from %s: not a folder, ignored", d)
            continue
        for dirpath, _, names in os.walk(d):
            for n in sorted(names):
                f = Path(dirpath) / n
                if f.is_file():
                    found.setdefault(sha256_file(f), f)
    return found


def download(url: str, timeout: float = 30.0) -> bytes | None:
    try:
        with urllib.request.urlopen(url, timeout=timeout) as r:
            return r.read()
    except OSError as e:  # URLError, timeouts, refused connections: offline here
        log.info("%s: not downloaded (%s)", url, e)
        return None


def convert(data: bytes, dest: Path, max_side: int, quality: int) -> tuple[int, int]:
    """Source bytes -> RGB JPEG at dest (long side <= max_side), atomically. Returns (width, height)."""
    im = ImageOps.exif_transpose(Image.open(io.BytesIO(data))).convert("RGB")
    s = max_side / max(im.size)
    if s < 1.0:
        im = im.resize((max(1, round(im.width * s)), max(1, round(im.height * s))), Image.LANCZOS)
    with atomic_path(dest, suffix=".jpg") as tmp:
        im.save(tmp, "JPEG", quality=quality, optimize=True)
    return im.size


def build(photos: list[dict], out: Path, dirs: list[Path], fetch: bool, max_side: int = 1024,
          quality: int = 90) -> tuple[list[dict], dict[str, str]]:
    """Build the bank in `out`. Returns (built index entries, {name: why missing})."""
    out.mkdir(parents=True, exist_ok=True)
    old = {}
    if (out / INDEX).is_file():
        try:
            old = {e["name"]: e for e in json.loads((out / INDEX).read_text())["photos"]}
        except (ValueError, KeyError, TypeError):
            log.warning("%s: unreadable, rebuilding every photo", out / INDEX)
    local = index_folders(dirs) if dirs else {}
    built, missing = [], {}
    for p in photos:
        dest = out / p["name"]
        prev = old.get(p["name"])
        if (prev and prev.get("source_sha256") == p["sha256"] and prev.get("max_side") == max_side
                and dest.is_file() and sha256_file(dest) == prev.get("sha256")):
            built.append(prev)  # already built from this very source: skip
            continue
        data = local[p["sha256"]].read_bytes() if p["sha256"] in local else None
        if data is None and fetch:
            data = download(source_url(p))
            if data is not None and sha256_bytes(data) != p["sha256"]:
                missing[p["name"]] = f"refused: downloaded file's sha256 {sha256_bytes(data)[:12]}... " \
                                     f"differs from the manifest's {p['sha256'][:12]}..."
                continue
        if data is None:
            how = "download failed (offline?)" if fetch else "not downloaded (--no-fetch)"
            missing[p["name"]] = f"no file with its sha256 in the --from folders; {how}"
            continue
        if sha256_bytes(data) != p["sha256"]:  # a local file changed after it was indexed
            missing[p["name"]] = "refused: local copy's sha256 differs from the manifest"
            continue
        w, h = convert(data, dest, max_side, quality)
        built.append({
            "name": p["name"], "width": w, "height": h, "sha256": sha256_file(dest),
            "source_sha256": p["sha256"], "max_side": max_side, "source": source_url(p),
            "licence": p["licence"], "open": p["open"],
            "author": p.get("author"), "origin": p.get("origin"), "tags": p["tags"],
        })
    keep = {e["name"] for e in built}
    for name in set(old) - keep:  # built before, now unselected or from another source: drop it
        if (out / name).is_file():
            (out / name).unlink()
    write_json_atomic(out / INDEX, {"photos": built, "missing": missing}, indent=1)
    return built, missing


def contact_sheet(out: Path, built: list[dict], dest: Path, cols: int = 8, tile: int = 160) -> None:
    """A grid of thumbnails (4:3 cells, name and licence under each) of the built bank, as a JPEG."""
    th, label = tile * 3 // 4, 12
    rows = (len(built) + cols - 1) // cols
    sheet = Image.new("RGB", (cols * tile, rows * (th + label)), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for i, e in enumerate(built):
        im = Image.open(out / e["name"]).convert("RGB")
        im = ImageOps.fit(im, (tile - 2, th - 2), Image.LANCZOS)
        x, y = (i % cols) * tile, (i // cols) * (th + label)
        sheet.paste(im, (x + 1, y + 1))
        draw.text((x + 2, y + th), f"{e['name'][:-4][:22]}", fill=(0, 0, 0))
    with atomic_path(dest, suffix=".jpg") as tmp:
        sheet.save(tmp, "JPEG", quality=80, optimize=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=DEFAULT_OUT, help=f"cache folder (default {DEFAULT_OUT})")
    ap.add_argument("--from", dest="dirs", action="append", default=[], metavar="DIR",
                    help="folder of already-downloaded source files, matched by sha256 (repeatable)")
    ap.add_argument("--manifest", type=Path, default=MANIFEST)
    ap.add_argument("--no-fetch", action="store_true", help="never download; build from --from only")
    ap.add_argument("--open-only", action="store_true",
                    help="only photos whose licence allows redistribution (skip research-only ones)")
    ap.add_argument("--sheet", type=Path, help="also write a contact sheet of the built bank (JPEG)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    doc = json.loads(args.manifest.read_text())
    photos = check_manifest(doc)
    if args.open_only:
        photos = [p for p in photos if p["open"]]
    out = Path(args.out).expanduser()
    if args.sheet and args.sheet.resolve().parent == out.resolve():
        ap.error("--sheet must lie outside --out (the bank folder is sampled as a whole)")
    built, missing = build(photos, out, [Path(d) for d in args.dirs], not args.no_fetch,
                           doc.get("max_side", 1024), doc.get("jpeg_quality", 90))
    for name, why in missing.items():
        print(f"missing {name}: {why}", file=sys.stderr)
    print(f"{out}: {len(built)} of {len(photos)} photos"
          + (f"; {len(missing)} missing (listed above, and in {out / INDEX})" if missing else ""))
    if args.sheet and built:
        contact_sheet(out, built, args.sheet)
        print(f"contact sheet: {args.sheet}")
    if not built:
        print("no background photo could be built: give --from a folder of the source files, or go online",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
