"""Uploaded photos, refused before they cost anything: too many bytes, a type that is not an image,
too many pixels (a decompression bomb: a small file that claims a huge image) are each an
`UploadError` with the HTTP status that says so. The client's file name is kept only as a label
(`display_name`), never as a path.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass

from PIL import Image, UnidentifiedImageError

from bike8d.errors import Bike8dError
from bike8d.photos.images import Photo, load_image

FORMATS = {"JPEG": "JPEG", "MPO": "JPEG", "PNG": "PNG", "WEBP": "WebP", "BMP": "BMP", "TIFF": "TIFF"}
ACCEPTED = "JPEG, PNG, WebP, BMP or TIFF"


@dataclass(frozen=True)
class Limits:
    max_bytes: int = 32 * 2**20  # one uploaded photo
    max_pixels: int = 60_000_000  # width x height of one photo (a 48 MP phone photo fits)

    @property
    def max_body(self) -> int:
        """A whole request: one photo and a few form fields."""
        return self.max_bytes + 64 * 2**10


class UploadError(Bike8dError):
    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def display_name(filename: str | None) -> str:
    """The client's file name reduced to a printable base name (for the predictions' `file_name`)."""
    name = (filename or "upload").replace("\\", "/").rsplit("/", 1)[-1]
    name = "".join(c for c in name if c.isprintable())[:200]
    return name if name not in ("", ".", "..") else "upload"


def read_photo(data: bytes, name: str, content_type: str | None, limits: Limits) -> Photo:
    """Bytes of an uploaded photo -> Photo (EXIF orientation applied), or UploadError:
    413 for too many bytes or pixels, 415 for a type that is not an accepted image, 422 unreadable."""
    if len(data) > limits.max_bytes:
        raise UploadError(413, f"image {name!r}: {len(data)} bytes is more than the limit of "
                               f"{limits.max_bytes} bytes")
    if content_type and not content_type.startswith("image/") and content_type != "application/octet-stream":
        raise UploadError(415, f"image {name!r}: type {content_type!r} is not an image ({ACCEPTED})")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as im:  # reads the header only
                fmt, (w, h) = im.format, im.size
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as e:
        raise UploadError(413, f"image {name!r}: too many pixels, refused as a decompression bomb ({e})") \
            from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError):
        raise UploadError(415, f"image {name!r}: not an image ({ACCEPTED} expected)") from None
    if fmt not in FORMATS:
        raise UploadError(415, f"image {name!r}: {fmt} is not accepted ({ACCEPTED} expected)")
    if w * h > limits.max_pixels:
        raise UploadError(413, f"image {name!r}: {w} x {h} = {w * h} pixels is more than the limit of "
                               f"{limits.max_pixels} (refused before decoding)")
    try:
        return load_image(name, file=io.BytesIO(data))
    except Bike8dError as e:
        raise UploadError(422, str(e)) from None
