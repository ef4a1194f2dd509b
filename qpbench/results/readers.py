"""Reading files that anyone may have written: bounded, without pickles, in one-line errors.

Every file qpbench reads is untrusted input. :func:`read_bounded` takes no more than a
limit of bytes (a path may name ``/dev/zero``); :func:`read_json` parses them without
letting a number or a nesting depth escape as anything but :class:`Unreadable`; and
:func:`read_npz` reads an ``.npz`` archive member by member, checking each array's header
(plain numbers or text, a shape its stored bytes can hold, a total within
:data:`MAX_NPZ_BYTES`) before a byte of its data is allocated, so that neither a pickle
nor a forged shape nor a zip bomb gets through. Their errors carry no file name: each
caller says which file, and what it was reading it for.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import math
import struct
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, cast

import numpy as np

from qpbench.untrusted import open_regular

MAX_TEXT_BYTES = 1 << 28
"""Largest JSON file read whole (256 MiB; a 30-lap run's results.json takes ~1 MB)."""
MAX_NPZ_BYTES = 1 << 32
"""Largest total of an ``.npz`` file's arrays (4 GiB; a 30-lap trace takes ~150 MB)."""
_KINDS = "biufU"
"""Array kinds read back: booleans, integers, floats and text; never objects or records."""
ZIP_ERRORS = (OSError, EOFError, ValueError, OverflowError, RuntimeError, NotImplementedError,
              struct.error, zlib.error, zipfile.BadZipFile, zipfile.LargeZipFile)
"""What :mod:`zipfile` and :mod:`numpy.lib.format` raise on a damaged archive: a bad
header, a bad CRC, an unknown compression method, an encrypted member, an offset past the
end, a header that does not parse."""


class Unreadable(ValueError):
    """A file that cannot be read as what it should be; the message says why, in one line."""


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (its type's name when it has none)."""
    return " ".join(str(exc).split()) or type(exc).__name__


def why(exc: BaseException) -> str:
    """Why a file could not be read, in a few words on one line."""
    if isinstance(exc, OSError):
        return exc.strerror or one_line(exc)
    return one_line(exc)


def read_bounded(path: Path, limit: int | None = None) -> bytes:
    """The bytes of ``path``; :class:`Unreadable` past ``limit`` (:data:`MAX_TEXT_BYTES`).

    ``OSError`` when the system cannot read it, or it is not a regular file (a pipe, a
    device: :func:`~qpbench.untrusted.open_regular`, which never blocks).
    """
    limit = MAX_TEXT_BYTES if limit is None else limit
    with open_regular(path) as fh:
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise Unreadable(f"larger than {limit} bytes")
    return data


def _no_constant(name: str) -> Any:
    raise Unreadable(f"holds {name}, which qpbench never writes there")


def read_json(path: Path, allow_nan: bool = False) -> Any:
    """The JSON document in ``path`` (``NaN`` and ``Infinity`` only with ``allow_nan``)."""
    data = read_bounded(path)
    hook = None if allow_nan else _no_constant
    try:
        return json.loads(data.decode("utf-8"), parse_constant=hook)
    except Unreadable:
        raise
    except UnicodeDecodeError:
        raise Unreadable("not UTF-8 text") from None
    except RecursionError:
        raise Unreadable("nested too deeply") from None
    except json.JSONDecodeError as exc:
        raise Unreadable(f"not valid JSON (truncated or corrupt?): {exc.msg} at line "
                         f"{exc.lineno}") from None
    except ValueError as exc:  # an integer of more digits than Python converts
        raise Unreadable(f"not valid JSON: {one_line(exc)}") from None


def read_csv(path: Path) -> Iterator[list[str]]:
    """The rows of the CSV file ``path`` (a regular file of UTF-8 text), one at a time.

    A name ending in ``.gz`` is read through gzip (how a committed example keeps its
    per-solve table small).

    Raises ``OSError`` when it cannot be opened or is not a regular file, :class:`Unreadable`
    when it is not CSV.
    """
    with open_regular(path) as raw:
        binary = gzip.GzipFile(fileobj=raw) if path.name.endswith(".gz") else raw
        fh = io.TextIOWrapper(cast(IO[bytes], binary), encoding="utf-8", newline="")
        try:
            yield from csv.reader(fh)
        except UnicodeDecodeError:
            raise Unreadable("not UTF-8 text") from None
        except csv.Error as exc:  # a field longer than csv takes, a NUL byte
            raise Unreadable(f"not valid CSV: {one_line(exc)}") from None
        except (gzip.BadGzipFile, EOFError, zlib.error) as exc:
            raise Unreadable(f"not valid gzip: {one_line(exc)}") from None


def read_npz(path: Path, limit: int | None = None) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` file ``path``, checked before it is allocated.

    Raises
    ------
    OSError
        When the file cannot be opened, or is not a regular file.
    Unreadable
        When it is not an archive of plain arrays that its bytes can hold.

    """
    with open_regular(path) as fh:
        try:
            return _members(fh, MAX_NPZ_BYTES if limit is None else limit)
        except Unreadable:
            raise
        except ZIP_ERRORS as exc:
            raise Unreadable(one_line(exc)) from exc


def _members(fh: IO[bytes], limit: int) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    with zipfile.ZipFile(fh) as archive:
        infos = archive.infolist()
        if sum(info.file_size for info in infos) > limit:
            raise Unreadable(f"its arrays would take more than {limit} bytes")
        for info in infos:
            key = info.filename.removesuffix(".npy")
            if key == info.filename or key in arrays:
                raise Unreadable(f"member {info.filename!r} is not one array of its own")
            with archive.open(info) as member:
                arrays[key] = _array(member, info.file_size, key)
    return arrays


def _array(member: IO[bytes], size: int, key: str) -> np.ndarray:
    """One ``.npy`` member of ``size`` bytes, its header checked before its data is read."""
    version = np.lib.format.read_magic(member)
    headers = {(1, 0): np.lib.format.read_array_header_1_0,
               (2, 0): np.lib.format.read_array_header_2_0}
    if version not in headers:
        raise Unreadable(f"array {key!r} is in .npy format {version}, not 1.0 or 2.0")
    shape, fortran, dtype = headers[version](member)
    if dtype.kind not in _KINDS or dtype.itemsize == 0 or dtype.fields or dtype.subdtype:
        raise Unreadable(f"array {key!r} is of type {dtype}, not plain numbers or text")
    if any(n < 0 for n in shape):
        raise Unreadable(f"array {key!r} has the shape {shape}")
    count = math.prod(shape)
    if count * dtype.itemsize > size:
        raise Unreadable(f"array {key!r} claims the shape {shape}, more than its member holds")
    flat = np.empty(count, dtype=dtype)
    if member.readinto(flat.view(np.uint8)) != flat.nbytes:  # type: ignore[attr-defined]
        raise Unreadable(f"array {key!r} is cut short")
    return flat.reshape(shape[::-1]).T if fortran else flat.reshape(shape)
