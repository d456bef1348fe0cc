"""Loading ``.npz`` archives from other tools without executing code from them.

``np.load(path, allow_pickle=True)`` runs whatever the archive's pickles say, so a crafted
file can run arbitrary code. This module never calls it. It opens the archive as the zip
file it is and reads each ``.npy`` member's header itself:

- plain (non-object) arrays are read with ``allow_pickle=False``;
- object arrays (the only members that hold a pickle) are refused unless the caller
  passes ``allow_pickle=True``; even then they go through :class:`RestrictedUnpickler`,
  which can build nothing but numpy arrays, dtypes and numpy scalars, plus the built-in
  containers and literals that pickle encodes as opcodes (dict, list, tuple, str, int,
  float, bool, None). The result is then checked to be such a plain container of arrays.

Anything else in the pickle (a function, a class, an ``os``/``builtins`` call...) makes
the load fail with :class:`InputError` before it is called.
"""

from __future__ import annotations

import io
import pickle
import struct
import tokenize
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import InputError

__all__ = ["RestrictedUnpickler", "as_float_array", "check_plain", "load_npz", "npz_keys"]

NPY_SUFFIX = ".npy"
# What numpy's header parser and zipfile raise on corrupt bytes: the header is a Python
# literal parsed with ``tokenize``/``ast`` (TokenError, SyntaxError, MemoryError on absurd
# nesting), zip headers are unpacked with ``struct``; all mean "not a valid .npy".
CORRUPT_MEMBER_ERRORS: tuple[type[BaseException], ...] = (
    ValueError,
    OSError,
    EOFError,
    zipfile.BadZipFile,
    SyntaxError,
    tokenize.TokenError,
    struct.error,
    KeyError,
    TypeError,
    OverflowError,
    MemoryError,
    RecursionError,
    NotImplementedError,  # an unsupported compression method
    RuntimeError,  # an encrypted member
    zlib.error,  # a corrupt deflate stream (np.savez_compressed)
)
MAX_NESTING = 16  # deepest container nesting check_plain accepts (SAM-Body4D uses 3)

# The only globals a numpy object-array pickle needs (numpy writes ``pickle.dump(array,
# protocol=3)``: ndarray via ``_reconstruct``, its dtype, numpy scalars in the elements).
# They are looked up from live objects rather than by module path, so pickles written by
# numpy 1.x (``numpy.core.multiarray``) and 2.x (``numpy._core.multiarray``) both resolve
# without importing whatever module a pickle names.
_RECONSTRUCT: Callable[..., Any] = np.zeros(1).__reduce__()[0]  # type: ignore[assignment]
_SCALAR: Callable[..., Any] = np.float64(0.0).__reduce__()[0]  # type: ignore[assignment]
_ALLOWED_GLOBALS: dict[tuple[str, str], Callable[..., Any]] = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("numpy.core.multiarray", "_reconstruct"): _RECONSTRUCT,
    ("numpy._core.multiarray", "_reconstruct"): _RECONSTRUCT,
    ("numpy.core.multiarray", "scalar"): _SCALAR,
    ("numpy._core.multiarray", "scalar"): _SCALAR,
}


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler whose globals are limited to numpy array reconstruction.

    ``find_class`` is the only way a pickle reaches a callable (GLOBAL, STACK_GLOBAL, INST
    and the copyreg EXT opcodes all go through it), so refusing everything outside
    :data:`_ALLOWED_GLOBALS` means no REDUCE can call anything else. Persistent ids are
    refused by the base class.
    """

    def find_class(self, module: str, name: str) -> Any:
        allowed = _ALLOWED_GLOBALS.get((module, name))
        if allowed is None:
            raise pickle.UnpicklingError(
                f"refusing to load global {module}.{name}: only numpy arrays, dtypes and "
                "scalars inside dicts/lists/tuples are accepted"
            )
        return allowed


def check_plain(value: Any, where: str, depth: int = 0) -> None:
    """Raise :class:`InputError` unless ``value`` is a plain container of arrays.

    Plain: ``None``, bool, int, float, str, bytes, numpy scalars, non-object ndarrays,
    object ndarrays / lists / tuples of plain values, and dicts with str keys.
    """
    if depth > MAX_NESTING:
        raise InputError(f"{where}: containers nested deeper than {MAX_NESTING} levels")
    if value is None or isinstance(value, bool | int | float | str | bytes | np.generic):
        return
    if isinstance(value, np.ndarray):
        if type(value) is not np.ndarray:
            raise InputError(f"{where}: array subclass {type(value).__name__} is not accepted")
        if value.dtype.hasobject:
            for i, item in enumerate(value.reshape(-1).tolist()):
                check_plain(item, f"{where}[{i}]", depth + 1)
        return
    if isinstance(value, list | tuple):
        for i, item in enumerate(value):
            check_plain(item, f"{where}[{i}]", depth + 1)
        return
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise InputError(f"{where}: dict key {key!r} is not a string")
            check_plain(item, f"{where}[{key!r}]", depth + 1)
        return
    raise InputError(f"{where}: a {type(value).__name__} is not a plain container of arrays")


def as_float_array(value: Any, where: str) -> np.ndarray:
    """``value`` as a float64 array, or :class:`InputError` naming ``where`` when it holds
    something that is not a real number (strings, complex numbers, objects)."""
    array = np.asarray(value) if not isinstance(value, np.ndarray) else value
    if array.dtype.kind not in "biuf":
        raise InputError(f"{where} holds {array.dtype.name} values; expected real numbers")
    return array.astype(np.float64, copy=False)


def _read_header(fp: Any) -> tuple[tuple[int, ...], bool, np.dtype]:
    version = np.lib.format.read_magic(fp)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(fp)
    if version == (2, 0):
        return np.lib.format.read_array_header_2_0(fp)
    if version == (3, 0):
        # Format 3.0 only changes the header encoding; numpy's private reader handles it
        # (``numpy.lib.format`` in numpy 1.x, ``numpy.lib._format_impl`` in 2.x).
        reader = getattr(np.lib.format, "_read_array_header", None)
        if reader is None:
            from numpy.lib import _format_impl

            reader = _format_impl._read_array_header  # type: ignore[attr-defined]
        return reader(fp, version)
    raise ValueError(f"unknown .npy format version {version[0]}.{version[1]}")


def npz_keys(path: str | Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Each member's (shape, dtype), read from the headers only (no data, no pickle)."""
    source = Path(path)
    out: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
    with _open_zip(source) as archive:
        for member in archive.namelist():
            key = member[: -len(NPY_SUFFIX)] if member.endswith(NPY_SUFFIX) else member
            try:
                with archive.open(member) as fp:
                    shape, _, dtype = _read_header(fp)
            except CORRUPT_MEMBER_ERRORS as exc:
                raise InputError(f"{source}: member {member!r} is not a valid .npy: {exc}") from exc
            out[key] = (shape, dtype)
    return out


def not_a_file(path: str | Path, expected: str = "a regular file") -> str:
    """Why ``path`` is not a regular file to read, for an error message: missing, a
    directory, or a device, FIFO or socket (a FIFO would block the run, ``/dev/zero``
    never end)."""
    p = Path(path)
    if not p.exists():
        return "no such file" if not p.is_symlink() else "a broken symbolic link"
    if p.is_dir():
        return f"is a directory; expected {expected}"
    kind = next(
        (
            name
            for test, name in (
                (p.is_fifo, "a FIFO"),
                (p.is_char_device, "a character device"),
                (p.is_block_device, "a block device"),
                (p.is_socket, "a socket"),
            )
            if test()
        ),
        "not a regular file",
    )
    return f"is {kind}, not a regular file; expected {expected}"


def _open_zip(source: Path) -> zipfile.ZipFile:
    if not source.is_file():
        raise InputError(f"{source}: {not_a_file(source, 'an .npz archive')}")
    try:
        return zipfile.ZipFile(source)
    except CORRUPT_MEMBER_ERRORS as exc:
        raise InputError(f"{source}: not a readable .npz archive ({exc})") from exc


def load_npz(
    path: str | Path, *, allow_pickle: bool = False, option: str = "allow_pickle"
) -> dict[str, Any]:
    """Read every member of an ``.npz`` without running code from it.

    Args:
        path: the archive.
        allow_pickle: accept object arrays, decoded by :class:`RestrictedUnpickler` and
            checked with :func:`check_plain`. Off by default: such members are refused.
        option: the user-facing name of ``allow_pickle`` for error messages (e.g.
            ``"observer.allow_pickle"``).

    Returns:
        ``{key: value}``; plain members are ndarrays, object members are whatever plain
        containers they held (``np.savez(data=None)`` gives ``None``, a list of dicts
        gives that list).

    Raises:
        InputError: the file is missing or not an archive, a member is corrupt, an object
            member is present without ``allow_pickle``, or its pickle asks for anything
            beyond numpy arrays in plain containers.
    """
    source = Path(path)
    out: dict[str, Any] = {}
    with _open_zip(source) as archive:
        for member in archive.namelist():
            key = member[: -len(NPY_SUFFIX)] if member.endswith(NPY_SUFFIX) else member
            try:
                with archive.open(member) as fp:
                    shape, fortran, dtype = _read_header(fp)
                    if not dtype.hasobject:
                        out[key] = _read_plain(archive, member, shape, dtype)
                        continue
                    if not allow_pickle:
                        raise InputError(
                            f"{source}: member {key!r} is an object array {shape}, which only "
                            "a pickle can decode; it was not loaded. If you trust the file, "
                            f"pass {option}=true: it is then decoded with a restricted "
                            "unpickler that accepts numpy arrays in dicts/lists only"
                        )
                    out[key] = _read_object(fp, shape, fortran, f"{source}[{key!r}]")
            except InputError:
                raise
            except CORRUPT_MEMBER_ERRORS as exc:
                raise InputError(f"{source}: member {key!r} is not a valid .npy: {exc}") from exc
    return out


def _read_plain(
    archive: zipfile.ZipFile, member: str, shape: tuple[int, ...], dtype: np.dtype
) -> np.ndarray:
    # A corrupt header can promise any shape; numpy would allocate it before reading. The
    # member's real size bounds what it can hold, so a lying header is refused up front.
    promised = int(np.prod(shape, dtype=object)) * dtype.itemsize
    stored = archive.getinfo(member).file_size
    if promised > stored:
        raise ValueError(
            f"its header promises {shape} {dtype} ({promised} bytes) but the member holds "
            f"{stored} bytes"
        )
    # Re-open so numpy reads the header itself; it refuses pickles with allow_pickle=False.
    with archive.open(member) as fp:
        data = io.BytesIO(fp.read())
    return np.lib.format.read_array(data, allow_pickle=False)


def _read_object(fp: Any, shape: tuple[int, ...], fortran: bool, where: str) -> Any:
    try:
        value = RestrictedUnpickler(fp).load()
    except pickle.UnpicklingError as exc:
        raise InputError(f"{where}: {exc}") from exc
    except Exception as exc:  # any other failure inside a hostile or corrupt pickle
        raise InputError(f"{where}: the pickle could not be decoded safely: {exc}") from exc
    if not isinstance(value, np.ndarray) or value.shape != tuple(shape):
        raise InputError(
            f"{where}: the header promises an object array {shape}, the pickle holds "
            f"{type(value).__name__} {getattr(value, 'shape', '')}"
        )
    if fortran:
        value = np.asfortranarray(value)
    check_plain(value, where)
    # 0-d object arrays are how np.savez stores a single object (None, a dict, a list).
    return value.item() if value.ndim == 0 else value.tolist()
