"""The Lytro .lfp container and its 12-bit packed Bayer raw image (first-generation camera).

Layout (big-endian lengths, after nrpatel/lfptools)::

    file header   89 'LFP' 0D 0A 1A 0A 00 00 00 01 | u32 length = 0
    section       12-byte magic (89 'LFM' ... metadata, 89 'LFC' ... content) | u32 data length |
                  80-byte "sha1-<40 hex>" NUL padded | data | zero padding to a 16-byte boundary

The first LFM section is a JSON table of contents naming the image, metadata and private-metadata sections by
sha1. A raw capture's image is 12-bit Bayer, two pixels in three bytes (big-endian nibble order).
Parsing is strict and bounded: every length is checked against the bytes actually present before slicing, and
every section's sha1 is verified (:class:`LfpIntegrityError`).
"""

from __future__ import annotations

import hashlib
import json
import struct
from dataclasses import dataclass, field

import numpy as np

from glassloc_ros.lytro.errors import LfpFormatError, LfpIntegrityError

FILE_MAGIC = b"\x89LFP\r\n\x1a\n\x00\x00\x00\x01"
LFM_MAGIC = b"\x89LFM\r\n\x1a\n\x00\x00\x00\x00"
LFC_MAGIC = b"\x89LFC\r\n\x1a\n\x00\x00\x00\x00"
SHA1_FIELD = 80
MAX_SECTIONS = 64
#: Largest JSON section accepted (metadata of real files is tens of kB).
MAX_JSON = 4 * 1024 * 1024
#: Largest raw image side accepted (the first-generation sensor is 3280 px).
MAX_SIDE = 8192


def sha1_ref(data: bytes) -> str:
    return "sha1-" + hashlib.sha1(data).hexdigest()


@dataclass(frozen=True)
class Section:
    kind: str  # "LFM" (metadata) or "LFC" (content)
    data: bytes

    @property
    def ref(self) -> str:
        return sha1_ref(self.data)


def write_container(sections: list[Section]) -> bytes:
    """Serialise sections into .lfp bytes (file header, then each section with its sha1 and padding)."""
    out = bytearray(FILE_MAGIC + struct.pack(">I", 0))
    for sec in sections:
        if sec.kind not in ("LFM", "LFC"):
            raise LfpFormatError(f"section kind must be LFM or LFC, got {sec.kind!r}")
        magic = LFM_MAGIC if sec.kind == "LFM" else LFC_MAGIC
        out += magic + struct.pack(">I", len(sec.data)) + sec.ref.encode().ljust(SHA1_FIELD, b"\0") + sec.data
        out += b"\0" * (-len(sec.data) % 16)
    return bytes(out)


def read_container(data: bytes, *, verify: bool = True) -> list[Section]:
    """Parse .lfp bytes into sections, verifying each sha1.

    Raises
    ------
    LfpFormatError
        Bad magic, truncated section, too many sections, non-zero padding or trailing bytes.
    LfpIntegrityError
        A section's data does not match its sha1.
    """
    data = bytes(data)
    if len(data) < 16 or data[:12] != FILE_MAGIC:
        raise LfpFormatError("not an .lfp file (bad file magic)")
    (hdr_len,) = struct.unpack_from(">I", data, 12)
    if hdr_len != 0:
        raise LfpFormatError(f"unexpected file header length {hdr_len}")
    pos = 16
    sections: list[Section] = []
    while pos < len(data):
        if len(sections) >= MAX_SECTIONS:
            raise LfpFormatError(f"more than {MAX_SECTIONS} sections")
        if len(data) - pos < 16 + SHA1_FIELD:
            raise LfpFormatError(f"truncated section header at offset {pos}")
        magic = data[pos : pos + 12]
        if magic == LFM_MAGIC:
            kind = "LFM"
        elif magic == LFC_MAGIC:
            kind = "LFC"
        else:
            raise LfpFormatError(f"bad section magic at offset {pos}")
        (length,) = struct.unpack_from(">I", data, pos + 12)
        ref_raw = data[pos + 16 : pos + 16 + SHA1_FIELD]
        start = pos + 16 + SHA1_FIELD
        padded = length + (-length % 16)
        if start + padded > len(data):
            raise LfpFormatError(f"section at offset {pos} claims {length} bytes, file has {len(data) - start}")
        body = data[start : start + length]
        if any(data[start + length : start + padded]):
            raise LfpFormatError(f"non-zero padding after section at offset {pos}")
        ref = ref_raw.split(b"\0", 1)[0]
        if any(ref_raw[len(ref) :]) or not ref.startswith(b"sha1-") or len(ref) != 45:
            raise LfpFormatError(f"malformed sha1 field at offset {pos}")
        if verify and ref.decode("ascii", "replace") != sha1_ref(body):
            raise LfpIntegrityError(f"{kind} section at offset {pos}: sha1 mismatch (corrupted data)")
        sections.append(Section(kind, body))
        pos = start + padded
    if not sections:
        raise LfpFormatError("no sections")
    return sections


# ------------------------------------------------------------------------------------------------ 12-bit raw
def pack12(image: np.ndarray) -> bytes:
    """Pack an (H, W) array of 12-bit values into 1.5 bytes per pixel (big-endian nibble order)."""
    img = np.asarray(image)
    if img.ndim != 2 or img.size % 2:
        raise LfpFormatError(f"raw image must be 2-D with an even pixel count, got shape {img.shape}")
    if img.size and (img.min() < 0 or img.max() > 4095):
        raise LfpFormatError("raw values must be in 0..4095")
    flat = img.astype(np.uint16).reshape(-1, 2)
    a, b = flat[:, 0], flat[:, 1]
    out = np.empty((flat.shape[0], 3), np.uint8)
    out[:, 0] = a >> 4
    out[:, 1] = ((a & 0xF) << 4) | (b >> 8)
    out[:, 2] = b & 0xFF
    return out.tobytes()


def unpack12(data: bytes, width: int, height: int) -> np.ndarray:
    """Inverse of :func:`pack12`: (height, width) uint16."""
    if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE) or (width * height) % 2:
        raise LfpFormatError(f"bad raw size {width}x{height}")
    if len(data) != width * height * 3 // 2:
        raise LfpFormatError(f"12-bit raw of {width}x{height} needs {width * height * 3 // 2} bytes, got {len(data)}")
    b = np.frombuffer(data, np.uint8).reshape(-1, 3).astype(np.uint16)
    out = np.empty((b.shape[0], 2), np.uint16)
    out[:, 0] = (b[:, 0] << 4) | (b[:, 1] >> 4)
    out[:, 1] = ((b[:, 1] & 0xF) << 8) | b[:, 2]
    return out.reshape(height, width)


# -------------------------------------------------------------------------------------------- raw captures
@dataclass
class RawCapture:
    """A decoded raw .lfp: the Bayer image plus its public and private metadata.

    Attributes
    ----------
    bayer : (H, W) uint16
        12-bit sensor values (black level included).
    metadata : dict
        Public frame metadata (``image``, ``devices``, ``camera``...), as in Lytro files.
    private : dict
        Private metadata (serial numbers; here also the simulation's calibrated camera model).
    """

    bayer: np.ndarray
    metadata: dict
    private: dict = field(default_factory=dict)

    @property
    def kind(self) -> str:
        return str(self.metadata.get("type", "lightField"))


def _json_bytes(obj: dict) -> bytes:
    return json.dumps(obj, sort_keys=True, allow_nan=False).encode()


def encode_raw_capture(capture: RawCapture) -> bytes:
    """Serialise a raw capture as an .lfp: TOC (LFM), metadata (LFM), private metadata (LFM), image (LFC)."""
    bayer = np.asarray(capture.bayer)
    h, w = bayer.shape
    meta = json.loads(_json_bytes(capture.metadata))
    image = meta.setdefault("image", {})
    image.update({"width": int(w), "height": int(h), "representation": "rawPacked"})
    image.setdefault("rawDetails", {})["pixelPacking"] = {"endianness": "big", "bitsPerPixel": 12}
    img = Section("LFC", pack12(bayer))
    md = Section("LFM", _json_bytes(meta))
    pm = Section("LFM", _json_bytes(capture.private))
    toc = {
        "picture": {
            "frameArray": [{"frame": {"metadataRef": md.ref, "privateMetadataRef": pm.ref, "imageRef": img.ref}}],
            "viewArray": [],
            "accelerationArray": [],
        },
        "version": {"major": 1, "minor": 0},
    }
    return write_container([Section("LFM", _json_bytes(toc)), md, pm, img])


def _load_json(sec: Section, what: str) -> dict:
    if len(sec.data) > MAX_JSON:
        raise LfpFormatError(f"{what} JSON of {len(sec.data)} bytes exceeds {MAX_JSON}")
    try:
        obj = json.loads(sec.data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise LfpFormatError(f"{what} is not valid JSON: {err}") from err
    if not isinstance(obj, dict):
        raise LfpFormatError(f"{what} must be a JSON object")
    return obj


def decode_raw_capture(data: bytes) -> RawCapture:
    """Parse .lfp bytes written by a camera (or :func:`encode_raw_capture`) into a :class:`RawCapture`.

    Raises
    ------
    LfpIntegrityError
        A sha1 mismatch.
    LfpFormatError
        Anything else malformed: bad TOC, missing referenced section, unsupported packing, bad image size.
    """
    sections = read_container(data)
    if sections[0].kind != "LFM":
        raise LfpFormatError("first section must be the LFM table of contents")
    toc = _load_json(sections[0], "table of contents")
    try:
        frame = toc["picture"]["frameArray"][0]["frame"]
        refs = {k: str(frame[k]) for k in ("metadataRef", "imageRef")}
        priv_ref = frame.get("privateMetadataRef")
    except (KeyError, IndexError, TypeError) as err:
        raise LfpFormatError(f"table of contents lacks picture.frameArray[0].frame refs: {err}") from err
    by_ref = {s.ref: s for s in sections[1:]}
    missing = [k for k, r in refs.items() if r not in by_ref]
    if missing:
        raise LfpFormatError(f"sections named in the table of contents are missing: {missing}")
    meta = _load_json(by_ref[refs["metadataRef"]], "metadata")
    private = _load_json(by_ref[str(priv_ref)], "private metadata") if priv_ref in by_ref else {}
    try:
        image = meta["image"]
        w, h = int(image["width"]), int(image["height"])
        packing = image["rawDetails"]["pixelPacking"]
    except (KeyError, TypeError, ValueError) as err:
        raise LfpFormatError(f"metadata lacks image size or pixel packing: {err}") from err
    if packing != {"endianness": "big", "bitsPerPixel": 12}:
        raise LfpFormatError(f"unsupported pixel packing {packing}")
    bayer = unpack12(by_ref[refs["imageRef"]].data, w, h)
    return RawCapture(bayer=bayer, metadata=meta, private=private)
