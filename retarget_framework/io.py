"""Atomic output: a file either keeps its old content or holds the complete new one.

Every writer goes through :func:`atomic_path`: the data goes to a temporary file in the
destination's directory (same filesystem, so the rename is atomic), is flushed to disk
with ``fsync``, and is renamed over the destination with :func:`os.replace`. On any
exception — ``KeyboardInterrupt`` included — the temporary file is removed and the
destination is left untouched, so a run never leaves a half-written file behind.

A run's directory is claimed the same way, by one atomic step: :func:`claim_run_dir`
creates a marker file exclusively, so two processes can never write into one directory.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import hashlib
import io
import json
import logging
import math
import os
import re
import tempfile
import zipfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from retarget_framework.errors import RetargetError

log = logging.getLogger(__name__)

INCOMPLETE_MARKER = "INCOMPLETE"  # present in a run directory until every sequence is written
TEMP_SUFFIX = ".tmp"  # temporary files are ``.<name>.<random>.tmp`` beside the destination
MAX_RUN_DIR_SUFFIX = 100_000  # claim_run_dir gives up after base-1 ... base-N


class OutputError(RetargetError):
    """An output file or directory could not be written; the message names the path."""


@functools.cache
def _file_mode() -> int:
    """Permission bits a plain ``open(path, "w")`` would give (``mkstemp`` uses 0600).

    The umask can only be read by setting it; doing it once per process keeps the window
    in which another thread could create a file with a changed umask negligible.
    """
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def _fsync_directory(directory: Path) -> None:
    """Make a rename in ``directory`` durable (POSIX); filesystems that cannot are skipped."""
    if not hasattr(os, "O_DIRECTORY"):
        return
    fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
            raise
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` when the block succeeds.

    The block writes the temporary file by any means (numpy, a renderer, ...). On normal
    exit the file is fsynced and atomically replaces ``path``; on any exception, including
    ``KeyboardInterrupt``, it is removed and the exception propagates unchanged.

    Raises:
        OutputError: the directory does not exist or is not writable, the block did not
            create the file, or the rename failed.
    """
    target = Path(path)
    directory = target.parent
    try:
        fd, tmp_name = tempfile.mkstemp(
            dir=directory, prefix=f".{target.name}.", suffix=TEMP_SUFFIX
        )
    except OSError as exc:
        raise OutputError(
            f"cannot create a temporary file for {target} in {directory}: {exc}"
        ) from exc
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        try:
            os.chmod(tmp, _file_mode())
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, target)
        except FileNotFoundError as exc:
            raise OutputError(
                f"writing {target}: the temporary file {tmp} was removed before the rename"
            ) from exc
        except OSError as exc:
            raise OutputError(f"cannot move the new {target} into place: {exc}") from exc
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    try:
        _fsync_directory(directory)
    except OSError as exc:
        raise OutputError(f"wrote {target} but cannot sync its directory: {exc}") from exc


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; return the path."""
    target = Path(path)
    with atomic_path(target) as tmp:
        try:
            with open(tmp, "wb") as f:
                f.write(data)
        except OSError as exc:
            raise OutputError(f"cannot write {target}: {exc}") from exc
    return target


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (no newline translation); return the path."""
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_save_npz(path: str | os.PathLike[str], **arrays: ArrayLike) -> Path:
    """Save ``arrays`` as an uncompressed ``.npz`` at ``path`` atomically; return the path.

    Object arrays are refused so the file loads with ``np.load(allow_pickle=False)``.
    """
    target = Path(path)
    converted = {name: np.asarray(value) for name, value in arrays.items()}
    objects = [name for name, value in converted.items() if value.dtype.hasobject]
    if objects:
        raise OutputError(
            f"cannot save {target}: arrays {objects} have object dtype, which needs pickle "
            "to load; convert strings to a unicode array (dtype=str)"
        )
    return atomic_write_bytes(target, npz_bytes(converted))


def json_text(value: Any, *, sort_keys: bool = False) -> str:
    """``value`` as strict JSON (RFC 8259), indented by 2, with a final newline.

    An undefined number (NaN or ±inf: a metric without the data to define it; its reason
    is in ``report.md``) is written as ``null``. Python's default, the bare literals
    ``NaN``/``Infinity``, is not JSON: ``JSON.parse``, ``jq`` and most languages' parsers
    reject the whole file. ``allow_nan=False`` stays on behind the conversion, so a
    non-finite number that reaches the encoder another way fails here, in the tests, not
    in a user's parser. :func:`loads_json` reads ``null`` back as NaN.
    """
    return (
        json.dumps(_undefined_as_null(value), indent=2, sort_keys=sort_keys, allow_nan=False) + "\n"
    )


def _undefined_as_null(value: Any) -> Any:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _undefined_as_null(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_undefined_as_null(item) for item in value]
    return value


def atomic_write_json(path: str | os.PathLike[str], value: Any, *, sort_keys: bool = False) -> Path:
    """Write ``value`` to ``path`` as :func:`json_text`, atomically; return the path.

    Raises:
        OutputError: ``value`` holds something JSON cannot represent (named with the path).
    """
    target = Path(path)
    try:
        text = json_text(value, sort_keys=sort_keys)
    except (TypeError, ValueError) as exc:
        raise OutputError(f"cannot write {target} as JSON: {exc}") from exc
    return atomic_write_text(target, text)


def loads_json(text: str) -> Any:
    """Parse JSON the product wrote: ``null`` is read back as NaN, so a reader computes
    with the numbers the run had (and files from before, with bare ``NaN``, still parse).
    """
    return _null_as_nan(json.loads(text))


def _null_as_nan(value: Any) -> Any:
    if value is None:
        return float("nan")
    if isinstance(value, dict):
        return {key: _null_as_nan(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_null_as_nan(item) for item in value]
    return value


ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)  # fixed member time stamps: identical inputs, identical bytes


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """An uncompressed ``.npz`` archive of ``arrays``, byte-for-byte reproducible.

    ``np.savez`` stamps every member with the current time, so two runs with identical
    results would differ; this writer fixes the stamps and the member order.
    """
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        for name, value in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=ZIP_EPOCH)
            info.external_attr = 0o644 << 16
            with archive.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
    return buffer.getvalue()


def claim_run_dir(
    base: str | os.PathLike[str], marker: str, results: Sequence[str]
) -> tuple[Path, bool]:
    """Claim an output directory for this process alone; return it and whether it was made.

    ``base`` itself unless it holds earlier results (a path matching one of the glob
    patterns ``results``) or another run's ``marker``; otherwise the first of ``base-1``,
    ``base-2``, ... that holds neither. The claim is the exclusive creation
    (``O_CREAT | O_EXCL``) of ``marker`` in the directory: of any number of processes
    racing for one directory exactly one creates it, and the others move on to the next
    name. Looking first ("is it empty?", "is there a summary yet?") cannot do this: two
    racers both see a free directory and write into it together. The caller owns the
    marker from then on and removes it when its results are complete.

    Raises:
        OutputError: a directory cannot be created (the message names it), or every
            candidate is taken.
    """
    base = Path(base)
    for i in range(MAX_RUN_DIR_SUFFIX + 1):
        candidate = base if i == 0 else base.with_name(f"{base.name}-{i}")
        if _holds_any(candidate, results):
            continue  # finished results: not even a transient marker goes there
        created = _make_directory(candidate)
        if created is None or not _create_exclusive(candidate / marker):
            continue  # a file of that name, or another run is (or was, until it died) there
        if _holds_any(candidate, results):  # a run finished between the look and the claim
            (candidate / marker).unlink()
            continue
        return candidate, created
    raise OutputError(
        f"no free output directory: {base} and {base.name}-1 ... {base.name}-"
        f"{MAX_RUN_DIR_SUFFIX} all hold results or another run's {marker}; choose another "
        "output.dir"
    )


def _holds_any(directory: Path, patterns: Sequence[str]) -> bool:
    return directory.is_dir() and any(
        next(directory.glob(pattern), None) is not None for pattern in patterns
    )


def _make_directory(path: Path) -> bool | None:
    """Create ``path`` and its parents: True if created, False if it was a directory
    already, None if something else has the name."""
    try:
        path.mkdir(parents=True)
        return True
    except FileExistsError:
        return False if path.is_dir() else None
    except OSError as exc:
        raise OutputError(f"cannot create the output directory {path}: {exc}") from exc


def _create_exclusive(path: Path) -> bool:
    """Create the empty file ``path`` unless it exists (atomically); True if created."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except FileExistsError:
        return False
    except OSError as exc:
        raise OutputError(f"cannot create {path}: {exc}") from exc
    os.close(fd)
    return True


_UNSAFE_NAME = re.compile(r"[^A-Za-z0-9._-]+")
MAX_FOLDER_CHARS = 96  # of a sanitised name before its hash; far below NAME_MAX (255 bytes)
NAME_HASH_CHARS = 12  # hex digits of the name's SHA-256 (48 bits) after a sanitised name


def _sanitised(name: str) -> str:
    return _UNSAFE_NAME.sub("_", name).lstrip(".")


def _name_digest(name: str) -> str:
    # surrogateescape: a file name that is not UTF-8 hashes as its own bytes
    return hashlib.sha256(name.encode("utf-8", "surrogateescape")).hexdigest()


def sequence_folder(name: str) -> str:
    """The folder of sequence ``name`` in a run directory (one path component).

    The name itself when it is a safe folder name (characters ``[A-Za-z0-9._-]``, no
    leading dot, at most :data:`MAX_FOLDER_CHARS`); otherwise its sanitised form (each
    run of other characters becomes ``_``, leading dots go, cut to the maximum) and
    ``-`` and the first :data:`NAME_HASH_CHARS` hex digits of the name's SHA-256.
    Sanitising alone sends names that differ only in what it replaces to one folder
    (``日本`` and ``中国`` are both ``_``), where the last would overwrite the others; the
    hash keeps them apart and, unlike a counter, gives a sequence the same folder in every
    run whatever else ran (shards, reruns, readers that know only the name).
    """
    cleaned = _sanitised(name)[:MAX_FOLDER_CHARS]
    if name and cleaned == name:
        return name
    return f"{cleaned or 'sequence'}-{_name_digest(name)[:NAME_HASH_CHARS]}"


def sequence_folders(names: Sequence[str]) -> dict[str, str]:
    """Distinct folders for the sequences of one run: ``name → folder``.

    Each is :func:`sequence_folder`, unless that equals an earlier one of the run up to
    case (one folder on a case-insensitive filesystem, macOS's and Windows' default) or
    is another name's hashed form: then the name's full 64-digit hash follows instead.

    Raises:
        OutputError: a name is listed twice (its results would overwrite each other).
    """
    folders: dict[str, str] = {}
    taken: set[str] = set()  # casefolded
    for name in names:
        if name in folders:
            raise OutputError(
                f"the observer lists sequence {name!r} twice: its results would overwrite "
                "each other; give every sequence a distinct name"
            )
        folder = sequence_folder(name)
        if folder.casefold() in taken:
            cleaned = _sanitised(name)[:MAX_FOLDER_CHARS]
            folder = f"{cleaned or 'sequence'}-{_name_digest(name)}"
        folders[name] = folder
        taken.add(folder.casefold())
    return folders


def safe_child(parent: str | os.PathLike[str], name: str) -> Path:
    """``parent / name`` for an untrusted name (a sequence name from a file or directory).

    Characters outside ``[A-Za-z0-9._-]`` become ``_`` and leading dots are dropped, so the
    result is one path component strictly inside ``parent``, never ``..`` or absolute.
    """
    cleaned = _sanitised(name)
    if not cleaned:
        raise OutputError(f"sequence name {name!r} has no usable characters for a directory")
    base = Path(parent).resolve()
    child = (base / cleaned).resolve()
    if child.parent != base:
        raise OutputError(f"sequence name {name!r} would write outside {base}")
    return child


def user_cache_dir(name: str, env: str | None = None, *, create: bool = True) -> Path:
    """A writable cache directory for ``name`` (created), the one place every stage and
    plugin gets its cache from: ``$<env>`` when that variable is set, else
    ``$XDG_CACHE_HOME/<name>``, else ``~/.cache/<name>``.

    A location that cannot be created or written (a read-only or missing home, a path under
    a file) degrades to ``<tmp>/retarget-<uid>/<name>`` with one warning naming it and the
    variable that chooses another place; a cache is an optimisation, not a reason to fail.

    ``create=False`` returns the preferred location as is, creating nothing (for a stage
    that may not use its cache).

    Raises:
        OutputError: the temporary fallback cannot be created either (both paths named).
    """
    if env and os.environ.get(env):
        preferred = Path(os.environ[env]).expanduser()
    else:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        preferred = Path(base).expanduser() / name
    if not create:
        return preferred
    try:
        return _writable_dir(preferred)
    except OSError as exc:
        fallback = Path(tempfile.gettempdir()) / f"retarget-{os.getuid()}" / name
        try:
            path = _writable_dir(fallback)
        except OSError as exc2:
            raise OutputError(
                f"no writable cache directory for {name}: {preferred} ({exc.strerror or exc}) "
                f"and {fallback} ({exc2.strerror or exc2}); set "
                f"{env or 'XDG_CACHE_HOME'} to a writable directory"
            ) from exc2
        if preferred not in _FALLBACKS_WARNED:  # once per process (and its forked workers)
            _FALLBACKS_WARNED.add(preferred)
            log.warning(
                "cache directory %s is not writable (%s); using %s (set %s to choose one)",
                preferred,
                exc.strerror or exc,
                path,
                env or "XDG_CACHE_HOME",
            )
        return path


_FALLBACKS_WARNED: set[Path] = set()


@functools.cache
def prepare_matplotlib() -> None:
    """Call before matplotlib's first import. Where its configuration directory
    (``$MPLCONFIGDIR``, else ``$XDG_CONFIG_HOME/matplotlib``, else
    ``~/.config/matplotlib``) cannot be created or written -- a read-only home --
    matplotlib warns twice on every run and rebuilds its font cache in a new temporary
    directory each time; point it at :func:`user_cache_dir` instead (one warning at most,
    that function's, when the cache falls back too). A writable location is left alone:
    the user's own matplotlib settings stay in force."""
    if os.environ.get("MPLCONFIGDIR"):
        return
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    try:
        _writable_dir(Path(base).expanduser() / "matplotlib")
    except OSError:
        os.environ["MPLCONFIGDIR"] = str(user_cache_dir("retarget-framework/matplotlib"))


def _writable_dir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    if not os.access(path, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, "not writable", str(path))
    return path
