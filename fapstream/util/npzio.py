"""Reading ``.npz`` archives from users without trusting them.

Every member's ``.npy`` header is read and checked (no object arrays, a known dtype kind, the shape's
size matching the member's real size in the archive, the declared size within a limit) *before*
any data is decompressed, so a small archive cannot make the reader allocate gigabytes, and a
failure is one :class:`~fapstream.errors.FapstreamError` naming the file and the member. Large
arrays can be read a row at a time (:meth:`Npz.rows`), so memory does not grow with them.
"""

from __future__ import annotations

import os
import zipfile
import zlib
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from ..errors import FapstreamError
from .text import one_line

MAX_MEMBER_BYTES = 1 << 30  # 1 GiB: a member an archive may declare (a 100k-vertex, 200-entry bank is 240 MB)
MAX_MEMBERS = 256
# what a damaged archive raises while a member is read (a bad CRC, a broken deflate stream, a short file)
ARCHIVE_ERRORS = (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError)


@dataclass(frozen=True)
class Member:
    """One array of an archive, as its header declares it."""

    name: str
    shape: tuple[int, ...]
    dtype: np.dtype
    offset: int  # bytes of the .npy header before the data

    @property
    def nbytes(self) -> int:
        """Bytes of the array's data."""
        return int(np.prod(self.shape, dtype=np.int64)) * self.dtype.itemsize


class Npz:
    """An opened archive whose members' headers were checked; ``with Npz(path, "bank") as z: z.array("faces")``."""

    def __init__(self, path: str | os.PathLike, what: str = "archive", max_member_bytes: int = MAX_MEMBER_BYTES,
                 streamed: tuple[str, ...] = ()):
        self.path = os.fspath(path)
        self.what = what
        try:
            self._zip = zipfile.ZipFile(self.path)
        except (OSError, zipfile.BadZipFile, ValueError) as e:
            raise FapstreamError(f"{self.path}: not a readable .npz {what} ({one_line(e, 120)})") from None
        infos = [i for i in self._zip.infolist() if i.filename.endswith(".npy")]
        if len(self._zip.infolist()) > MAX_MEMBERS:
            self.close()
            raise FapstreamError(f"{self.path}: {len(self._zip.infolist())} members; "
                                 f"a {what} has at most {MAX_MEMBERS}")
        self.members: dict[str, Member] = {}
        try:
            for info in infos:
                m = self._header(info)
                # streamed members (read a row at a time) may be larger than what is ever held at once
                if m.nbytes > max_member_bytes and m.name not in streamed:
                    raise self.error(m.name, f"declares {m.nbytes / 2**20:.0f} MiB; at most "
                                             f"{max_member_bytes / 2**20:.0f} MiB")
                self.members[m.name] = m
        except BaseException:
            self.close()
            raise

    def error(self, member: str, message: str) -> FapstreamError:
        """A FapstreamError naming the file and the member."""
        return FapstreamError(f"{self.path}: member {member!r}: {message}")

    def _header(self, info: zipfile.ZipInfo) -> Member:
        name = info.filename[:-4]
        try:
            with self._zip.open(info) as fh:  # also raises for a damaged local header
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                else:
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                offset = fh.tell()
        except FapstreamError:
            raise
        except Exception as e:  # the header itself is the untrusted part: any failure is a bad member
            raise self.error(name, f"not a readable array ({one_line(e, 120)})") from None
        if dtype.hasobject:
            raise self.error(name, "holds Python objects (pickled data); expected plain numbers")
        if fortran and len(shape) > 1:
            raise self.error(name, "is Fortran-ordered; expected C order (as numpy.savez writes)")
        m = Member(name, tuple(int(x) for x in shape), dtype, offset)
        if any(x < 0 for x in m.shape) or m.nbytes != info.file_size - offset:
            raise self.error(name, f"declares shape {m.shape} of {dtype} ({m.nbytes} bytes) but holds "
                                   f"{info.file_size - offset} bytes")
        return m

    def __contains__(self, name: str) -> bool:
        return name in self.members

    def member(self, name: str) -> Member:
        """The member's declared header; an error naming it when it is missing."""
        m = self.members.get(name)
        if m is None:
            raise FapstreamError(f"{self.path}: no member {name!r}; not a {self.what} "
                                 f"(members: {', '.join(sorted(self.members)) or 'none'})")
        return m

    def array(self, name: str, kinds: str = "fiub", ndim: int | None = None, shape: tuple | None = None,
              finite: bool = False) -> np.ndarray:
        """The member as an array after checking its dtype kind (``f`` float, ``i``/``u`` integer, ``b`` bool,
        ``U`` text), its rank or its shape (None entries match any size) and, with ``finite``, its values."""
        m = self.check(name, kinds, ndim, shape)
        try:
            with self._zip.open(name + ".npy") as fh:
                fh.seek(m.offset)
                data = fh.read(m.nbytes)
        except ARCHIVE_ERRORS as e:
            raise self.error(name, f"is damaged ({one_line(e, 120)})") from None
        if len(data) != m.nbytes:
            raise self.error(name, "ends early (a truncated archive)")
        a = np.frombuffer(data, dtype=m.dtype).reshape(m.shape).copy()
        if finite and a.dtype.kind == "f" and not np.isfinite(a).all():
            raise self.error(name, "holds NaN or infinite values")
        return a

    def check(self, name: str, kinds: str = "fiub", ndim: int | None = None, shape: tuple | None = None) -> Member:
        """The member's header after checking dtype kind, rank and shape (see :meth:`array`)."""
        m = self.member(name)
        if m.dtype.kind not in kinds:
            want = {"f": "float", "i": "integer", "u": "unsigned", "b": "bool", "U": "text"}
            raise self.error(name, f"is {m.dtype}; expected {' or '.join(want.get(k, k) for k in kinds)} values")
        if ndim is not None and len(m.shape) != ndim:
            raise self.error(name, f"has shape {m.shape}; expected {ndim} dimension(s)")
        if shape is not None and (len(m.shape) != len(shape)
                                  or any(w is not None and w != s for w, s in zip(shape, m.shape, strict=True))):
            want = "(" + ", ".join("any" if w is None else str(w) for w in shape) + ")"
            raise self.error(name, f"has shape {m.shape}; expected {want}")
        return m

    def rows(self, name: str) -> Iterator[np.ndarray]:
        """The member's rows (first axis) one at a time, read from the archive as they are needed."""
        m = self.member(name)
        row_shape = m.shape[1:]
        row_bytes = int(np.prod(row_shape, dtype=np.int64)) * m.dtype.itemsize
        try:
            with self._zip.open(name + ".npy") as fh:
                fh.seek(m.offset)
                for _ in range(m.shape[0]):
                    data = fh.read(row_bytes)
                    if len(data) != row_bytes:
                        raise self.error(name, "ends early (a truncated archive)")
                    yield np.frombuffer(data, dtype=m.dtype).reshape(row_shape)
        except ARCHIVE_ERRORS as e:
            raise self.error(name, f"is damaged ({one_line(e, 120)})") from None

    def close(self) -> None:
        """Close the archive."""
        self._zip.close()

    def __enter__(self) -> "Npz":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

