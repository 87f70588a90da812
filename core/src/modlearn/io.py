"""Files that are never seen half-written, and the one container every component saves into."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zlib
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

import numpy as np

__all__ = ["ArrayFile", "FileFormatError", "atomic_write", "file_sha256", "read_arrays", "write_arrays"]


@contextmanager
def atomic_write(path: str | Path) -> Iterator[BinaryIO]:
    """Write ``path`` through a temporary file in the same folder, flushed to disk and renamed
    over ``path`` at the end: readers see the old file or the whole new one, never a part. If the
    block raises, ``path`` is left as it was and the temporary file is removed."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent if str(path.parent) else ".")
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes, in hex (what checkpoints record of each of their files)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# --- the array container --------------------------------------------------------------------

#: First 8 bytes of a container file.
MAGIC = b"MLARRAYS"
#: Version of the container layout itself (the contents have their own format name and version).
CONTAINER_VERSION = 1
_PREAMBLE = 16  # magic (8) + container version (u4) + header length (u4)
_KINDS = "biuf"  # bool, signed, unsigned, float: what a container holds (no objects, no strings)


class FileFormatError(ValueError):
    """A file is not the container expected; ``str()`` names the file and what is wrong."""


class ArrayFile(NamedTuple):
    """What :func:`read_arrays` returns: the writer's metadata and its named arrays."""

    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]


def write_arrays(
    path: str | Path, fmt: str, version: int, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]
) -> None:
    """Write named numpy arrays and JSON metadata into one file, atomically (:func:`atomic_write`).

    Layout (little-endian)::

        0    8 bytes  magic b"MLARRAYS"
        8    u4       container version (1)
        12   u4       header length H
        16   H bytes  JSON header: format, version, meta, data_bytes,
                      arrays: [{name, dtype, shape, offset}] (offset from the data start)
        16+H          the arrays' raw bytes (C order), back to back
        end-4 u4      CRC-32 of every byte before it

    ``fmt`` and ``version`` name what the file holds (e.g. "modlearn-predictor_counts", 2); the
    reader refuses any other. Arrays must be bool, integer or float."""
    specs, blobs, offset = [], [], 0
    for name, arr in arrays.items():
        arr = np.asarray(arr)
        if arr.dtype.kind not in _KINDS:
            raise TypeError(f"write_arrays: array '{name}' has dtype {arr.dtype}; only bool, int and float are stored")
        dt = arr.dtype.newbyteorder("<")
        b = np.ascontiguousarray(arr, dtype=dt).tobytes()
        specs.append({"name": str(name), "dtype": dt.str, "shape": list(arr.shape), "offset": offset})
        blobs.append(b)
        offset += len(b)
    header = {"format": fmt, "version": int(version), "meta": dict(meta), "data_bytes": offset, "arrays": specs}
    hbytes = json.dumps(header, sort_keys=True, allow_nan=True).encode()
    pre = MAGIC + np.array([CONTAINER_VERSION, len(hbytes)], "<u4").tobytes()
    with atomic_write(path) as f:
        crc = zlib.crc32(hbytes, zlib.crc32(pre))
        f.write(pre)
        f.write(hbytes)
        for b in blobs:
            crc = zlib.crc32(b, crc)
            f.write(b)
        f.write(np.array([crc], "<u4").tobytes())


def read_arrays(path: str | Path, fmt: str, version: int, *, older: Mapping[bytes, str] | None = None) -> ArrayFile:
    """Read what :func:`write_arrays` wrote, checking magic, length, checksum, the format name and
    its version; any problem raises :class:`FileFormatError` naming the file and what is wrong.
    ``older`` maps the first bytes of files an older modlearn wrote (before the container) to their
    description, e.g. ``{b"MLCOUNTS": "version 1"}``: such a file is refused by that name."""
    path = Path(path)

    def bad(problem: str) -> FileFormatError:
        return FileFormatError(f"{path}: not a readable {fmt} file: {problem}")

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(data) < _PREAMBLE + 4:
        raise bad(f"only {len(data)} bytes (truncated or empty)")
    for prefix, what in (older or {}).items():
        if data.startswith(prefix):
            raise bad(f"it is {fmt} {what}, written by an older modlearn; this modlearn reads version {version} only")
    if data[:8] != MAGIC:
        raise bad(f"magic {data[:8]!r} is not {MAGIC!r} (a foreign file or one of an older format)")
    cversion, hlen = (int(x) for x in np.frombuffer(data[8:16], "<u4"))
    if cversion != CONTAINER_VERSION:
        raise bad(f"container version {cversion}; this modlearn reads version {CONTAINER_VERSION}")
    if len(data) < _PREAMBLE + hlen + 4:
        raise bad(f"{len(data)} bytes, shorter than its header says (truncated)")
    try:
        header = json.loads(data[_PREAMBLE : _PREAMBLE + hlen])
        got_fmt, got_version, meta = header["format"], header["version"], header["meta"]
        data_bytes, specs = int(header["data_bytes"]), list(header["arrays"])
    except (ValueError, KeyError, TypeError) as exc:
        header = exc
    expected = _PREAMBLE + hlen + data_bytes + 4 if not isinstance(header, Exception) else len(data)
    if len(data) != expected:
        raise bad(f"{len(data)} bytes, its header says {expected} "
                  f"({'truncated' if len(data) < expected else 'trailing bytes'})")  # fmt: skip
    if zlib.crc32(data[:-4]) != int(np.frombuffer(data[-4:], "<u4")[0]):
        raise bad("checksum mismatch (the file is corrupted)")
    if isinstance(header, Exception):
        raise bad(f"the header is not valid ({header})")
    if got_fmt != fmt:
        raise bad(f"it holds '{got_fmt}'")
    if got_version != version:
        raise bad(f"format version {got_version}; this modlearn reads version {version} only")
    base, arrays = _PREAMBLE + hlen, {}
    try:
        for spec in specs:
            dt = np.dtype(spec["dtype"])
            shape = tuple(int(n) for n in spec["shape"])
            if dt.kind not in _KINDS or any(n < 0 for n in shape):
                raise ValueError(f"array '{spec['name']}': dtype {dt}, shape {shape}")
            count = int(np.prod(shape, dtype=np.int64))
            start = base + int(spec["offset"])
            if start < base or start + count * dt.itemsize > base + data_bytes:
                raise ValueError(f"array '{spec['name']}' lies outside the data")
            arr = np.frombuffer(data, dt, count=count, offset=start).reshape(shape)
            arrays[str(spec["name"])] = arr.astype(dt.newbyteorder("="), copy=True)
    except (ValueError, KeyError, TypeError) as exc:
        raise bad(f"the array table is not valid ({exc})") from None
    if not isinstance(meta, dict):
        raise bad("the metadata is not a mapping")
    return ArrayFile(meta, arrays)
