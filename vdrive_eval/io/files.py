"""Strict JSON reading and atomic writing shared by every reader and writer."""

from __future__ import annotations

import json
import math
import os
import tempfile
from contextlib import contextmanager
from itertools import chain
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from vdrive_eval.errors import input_error


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name} is not allowed")


#: the first bytes of formats that people pass where a JSON file is expected, and the hint to give.
_BINARY_SIGNATURES: tuple[tuple[bytes, str], ...] = (
    (b"\x80", "a Python pickle; another planner's output? read it with --input-format FORMAT "
              "(or vdrive-eval convert --from FORMAT)"),
    (b"PK\x03\x04", "a zip archive (a compact .npz ground truth or a torch checkpoint?)"),
    (b"\x93NUMPY", "a numpy .npy array"),
    (b"\x89PNG", "a PNG image"),
    (b"%PDF", "a PDF document"),
    (b"\x1f\x8b", "gzip-compressed; decompress it first"),
)


def describe_binary(head: bytes) -> str | None:
    """What a file that starts with ``head`` looks like when it is a binary format, else None."""
    for magic, what in _BINARY_SIGNATURES:
        if head.startswith(magic):
            return what
    return None


#: UTF-32 before UTF-16: a UTF-32-LE text starts with the UTF-16-LE byte-order mark too
_WIDE_ENCODINGS = ("utf-32", "utf-16", "utf-32-le", "utf-32-be", "utf-16-le", "utf-16-be")


def wide_text_encoding(data: bytes) -> str | None:
    """The UTF-16 / UTF-32 encoding that ``data`` is text in, else None.

    Decided on the first 4 KiB: a byte-order mark, or (without one) the first encoding in which they
    decode to printable text or whitespace. Binary data that merely contain NUL bytes (a checkpoint,
    an image) decode to control characters or not at all, so they are not taken for text."""
    import codecs

    head = data[:4096]
    boms = (codecs.BOM_UTF32_LE, codecs.BOM_UTF32_BE, codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)
    for enc in _WIDE_ENCODINGS if head.startswith(boms) else _WIDE_ENCODINGS[2:]:
        try:
            text = codecs.getincrementaldecoder(enc)().decode(head, final=False)
        except UnicodeDecodeError:
            continue
        if text and all(ch.isprintable() or ch in "\t\n\r" for ch in text.lstrip("\ufeff")):
            return enc
    return None


def require_file(path: str | os.PathLike, what: str = "a file") -> Path:
    """``path`` as a Path when it is an existing regular file; else InputError ``file not found``,
    ``is a folder, expected <what>`` (``what`` with its article: "a route XML file") or ``is not a
    regular file`` (a device such as /dev/zero, a named pipe, a socket: never read)."""
    path = Path(path)
    if not path.exists():
        raise input_error("file not found", path)
    if path.is_dir():
        raise input_error(f"is a folder, expected {what}", path)
    if not path.is_file():  # reading /dev/zero never ends, a named pipe blocks until someone writes
        raise input_error(f"is not a regular file (a device, named pipe or socket), expected {what}", path)
    return path


def read_text(path: str | os.PathLike, what: str = "JSON") -> str:
    """The UTF-8 text of ``path``, raising InputError (naming the file) for anything that is not:

    a missing file or a folder, a binary file (a pickle gets a hint to use ``--input-format``),
    UTF-16/UTF-32 text (:func:`wide_text_encoding`), other data with NUL bytes (binary; the offset of
    the first NUL is given), or bytes that are not UTF-8 (the offset of the first one is given). A
    UTF-8 byte-order mark is refused too: JSON (RFC 8259) forbids it, and silently stripping it would
    accept a file other tools reject.
    """
    path = require_file(path, f"a {what} file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise input_error(f"cannot read: {exc.strerror or exc}", path) from None
    binary = describe_binary(data[:8])
    if binary is not None:
        raise input_error(f"is not a {what} file: it looks like {binary}", path)
    wide = wide_text_encoding(data) if data.startswith((b"\xff\xfe", b"\xfe\xff")) or b"\x00" in data[:4] else None
    if wide is not None:
        name = wide.upper().removesuffix("-LE").removesuffix("-BE")
        raise input_error(f"is {name} text; {what} must be UTF-8 (re-save it as UTF-8)", path)
    if b"\x00" in data:
        raise input_error(f"is not a {what} file: it holds binary data (a NUL byte at offset {data.index(0)})", path)
    if data.startswith(b"\xef\xbb\xbf"):
        raise input_error(f"starts with a UTF-8 byte-order mark, which {what} does not allow "
                          "(re-save it as UTF-8 without BOM)", path)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise input_error(f"is not UTF-8 text: byte 0x{data[exc.start]:02x} at offset {exc.start}", path) from None


def unique_keys(path: str | os.PathLike, what: str = "key") -> Any:
    """An ``object_pairs_hook`` for :func:`read_json` that refuses an object with a key twice (JSON
    parsers disagree on which one wins, so a file that relies on it means different things to
    different tools): InputError naming the file and the key."""
    def hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in pairs:
            if k in out:
                raise input_error(f"the {what} {k[:60]!r} appears twice in one object", path, field=k[:60])
            out[k] = v
        return out
    return hook


def read_json(path: str | os.PathLike, object_pairs_hook=None, strict_numbers: bool = True) -> Any:
    """Parse a JSON file strictly (NaN/Infinity rejected), raising InputError that names the file.

    ``object_pairs_hook`` is passed to :func:`json.loads` (e.g. to reject duplicate keys). Besides
    malformed JSON, refused are: non-UTF-8 or binary files (:func:`read_text`), integers beyond
    int64 (numpy would hold them as objects or wrap them), numbers that overflow to inf (``1e999``) and
    nesting deeper than Python's recursion limit. ``strict_numbers=False`` skips the two number hooks
    (about 20% of the parse time of a number-heavy file) for a caller that checks every number's
    range and finiteness itself.
    """
    path = Path(path)
    text = read_text(path, "JSON")
    if not text.strip():
        raise input_error("file is empty", path)
    try:
        if not strict_numbers:
            return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=object_pairs_hook)
        return json.loads(text, parse_constant=_reject_constant, parse_float=_parse_float,
                          parse_int=_parse_int, object_pairs_hook=object_pairs_hook)
    except json.JSONDecodeError as exc:
        raise input_error(f"malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}", path) from None
    except RecursionError:
        raise input_error("JSON nested too deeply to read", path) from None
    except ValueError as exc:
        located = _locate_bad_number(text)
        if located is not None:
            field, why = located
            raise input_error(f"malformed JSON: {why}", path, field=field or None) from None
        raise input_error(f"malformed JSON: {exc}", path) from None


class _BadNumber:
    """Stands for a number :func:`read_json` refuses, while :func:`_locate_bad_number` finds its place."""

    __slots__ = ("why",)

    def __init__(self, why: str) -> None:
        self.why = why


def _locate_bad_number(text: str) -> tuple[str, str] | None:
    """(dotted field path, reason) of the first NaN / Infinity / overflowing or oversized number of a
    JSON text, found by parsing it again with hooks that mark such numbers instead of raising: only
    on the error path, so the refusal names the field ("samples[0].lidar_to_ego.x") and not just the file."""
    def constant(name: str) -> _BadNumber:
        return _BadNumber(f"non-finite number {name} is not allowed")

    def number(t: str) -> Any:
        try:
            return _parse_float(t)
        except ValueError as exc:
            return _BadNumber(str(exc))

    def integer(t: str) -> Any:
        try:
            return _parse_int(t)
        except ValueError as exc:
            return _BadNumber(str(exc))

    try:
        doc = json.loads(text, parse_constant=constant, parse_float=number, parse_int=integer)
    except (ValueError, RecursionError):
        return None
    stack: list[tuple[Any, str]] = [(doc, "")]
    while stack:  # depth first, in document order
        node, where_ = stack.pop()
        if isinstance(node, _BadNumber):
            return where_, node.why
        if isinstance(node, dict):
            stack.extend((v, f"{where_}.{k}" if where_ else str(k)) for k, v in reversed(list(node.items())))
        elif isinstance(node, list):
            stack.extend((v, f"{where_}[{i}]") for i, v in reversed(list(enumerate(node))))
    return None


#: integers beyond int64 are refused rather than held as Python objects, rounded or turned into inf.
MAX_JSON_INT = 2**63 - 1


def _parse_int(text: str) -> int:
    if len(text) > 20 or abs(int(text)) > MAX_JSON_INT:
        raise ValueError(f"integer {text[:30]}{'...' if len(text) > 30 else ''} is too large")
    return int(text)


def _parse_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text[:30]} overflows to infinity")
    return value


@contextmanager
def atomic_output(path: str | os.PathLike, buffering: int = -1) -> Iterator[Any]:
    """A binary file handle on a temporary file beside ``path``, renamed to ``path`` when the block
    ends without an error and removed otherwise.

    Missing parent folders are created. A path that cannot be written (a read-only folder, a parent
    that is a file, a path that is a folder, a full disk) is an InputError naming the path; nothing
    is left behind and an existing file at ``path`` is unchanged.
    """
    path = Path(path)
    try:
        if path.is_dir():
            raise input_error("is a folder, expected a file path to write", path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except (FileExistsError, NotADirectoryError):
        raise input_error("cannot write here: a parent of this path is a file, not a folder", path) from None
    except OSError as exc:
        raise input_error(f"cannot write here: {exc.strerror or exc}", path) from None
    # mkstemp creates the file 0600; give it the mode an ordinary open() would (0666 less the umask)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, "wb", buffering=buffering) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise input_error(f"cannot write here: {exc.strerror or exc}", path) from None
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_bytes_atomic(path: str | os.PathLike, data: Any) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and an atomic rename
    (:func:`atomic_output`: parents created, unwritable paths one InputError, nothing left behind).
    ``data``: bytes (or a buffer), or a callable that writes into the binary file handle it is given
    (an archive written straight to disk, never whole in memory)."""
    with atomic_output(path) as fh:
        data(fh) if callable(data) else fh.write(data)
    return Path(path)


def make_output_folder(path: str | os.PathLike) -> Path:
    """Create the output folder ``path`` (and its parents); InputError naming it when that is impossible."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise input_error("cannot write here: this path or one of its parents is a file, not a folder",
                          path) from None
    except OSError as exc:
        raise input_error(f"cannot write here: {exc.strerror or exc}", path) from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise input_error("cannot write here: the folder is not writable", path)
    return path


# ----------------------------------------------------------------------------- output guard

def _identity(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


def _named(items: Any) -> list[tuple[str, Path]]:
    """``{label: path}``, ``[(label, path)]`` or ``[path]`` -> ``[(label, Path)]`` without the Nones."""
    if isinstance(items, dict):
        items = list(items.items())
    out = []
    for item in items or ():
        label, p = item if isinstance(item, tuple) else ("input", item)
        if p is None:
            continue
        if isinstance(p, (list, tuple)):
            out += [(label, Path(q)) for q in p if q is not None]
        else:
            out.append((label, Path(p)))
    return out


#: when an output has other hard links, at most this many files of an input folder are compared with it.
_MAX_FOLDER_FILES = 200_000


def _resolve(p: Path) -> Path:
    """``p`` with every symbolic link resolved; InputError naming it for a link loop (which
    :meth:`Path.resolve` reports as RuntimeError or OSError, by Python version)."""
    try:
        return p.resolve()
    except (RuntimeError, OSError) as exc:
        raise input_error(f"cannot follow this path's symbolic links ({exc})", p) from None


def _under(p: Path, root: Path) -> bool:
    return p == root or root in p.parents


def _linked_into(out_ident: tuple[int, int], folder: Path) -> Path | None:
    """A file under ``folder`` that is the same file as the output (a hard link), or None."""
    for n, q in enumerate(folder.rglob("*")):
        if n >= _MAX_FOLDER_FILES:
            return None
        if _identity(q) == out_ident and q.is_file():
            return q
    return None


def check_outputs(outputs: Any, inputs: Any, folders: Any = ()) -> None:
    """Refuse to run when writing an output would destroy an input (InputError naming both paths).

    ``outputs`` are the files the command will write and ``folders`` the folders it will write into,
    each as ``{label: path}`` or ``[(label, path)]`` (None entries are skipped); ``inputs`` are the
    files and folders it reads (a folder stands for every file under it). Refused are:

    - an output file that is an input file: the same path after resolving symbolic links, or the
      same file through a hard link (same device and inode);
    - an output file that already exists inside an input folder (the command reads that folder's
      files), or that is an input folder;
    - two outputs that are the same file (the second would overwrite the first);
    - an output folder that holds an input file or folder (a report written over a variant's own
      file). Writing a new file into an input folder is allowed.

    Call it before reading the inputs, so that a refused run has no effect at all. Cheap: an input
    folder is only scanned when an output already exists with other hard links.
    """
    outs, dirs, ins = _named(outputs), _named(folders), _named(inputs)
    resolved_ins = [(label, p, _resolve(p), p.is_dir()) for label, p in ins if p.exists()]
    seen: dict[Path, tuple[str, Path]] = {}
    for label, out in outs:
        resolved = _resolve(out)
        ident = _identity(out)
        linked = ident is not None and out.is_file() and os.stat(out).st_nlink > 1
        for in_label, given, in_resolved, is_dir in resolved_ins:
            if is_dir:
                if resolved == in_resolved:
                    raise input_error(f"{label} is the input folder {given} ({in_label})", out)
                if _under(resolved, in_resolved) and out.is_file():
                    raise input_error(f"{label} is a file inside the input folder {given} ({in_label}), which "
                                      "the command reads; writing it would destroy an input: choose another "
                                      "output path", out)
                other = _linked_into(ident, given) if linked else None
                if other is not None:
                    raise input_error(f"{label} is the same file as the input {other} ({in_label}) (through a "
                                      "link); writing it would destroy the input: choose another output path", out)
            elif resolved == in_resolved or (ident is not None and ident == _identity(given)):
                how = "" if resolved == in_resolved else " (through a link)"
                raise input_error(f"{label} is the same file as the input {given} ({in_label}){how}; writing "
                                  "it would destroy the input: choose another output path", out)
        if resolved in seen:
            other_label, other = seen[resolved]
            raise input_error(f"{label} and {other_label} ({other}) are the same file; give each its own path", out)
        seen[resolved] = (label, out)
    for label, folder in dirs:
        root = _resolve(folder)
        for in_label, given, in_resolved, is_dir in resolved_ins:
            if _under(in_resolved, root):
                what = "input folder" if is_dir else "input"
                raise input_error(f"{label} would be written into the folder that holds the {what} {given} "
                                  f"({in_label}); choose another output folder", folder)


def check_claimed_size(count: int, min_bytes_each: int, path: str | os.PathLike, what: str,
                       field: object = None, record: object = None) -> None:
    """InputError (naming ``field``) when a file claims ``count`` items of at least ``min_bytes_each``
    bytes each but is smaller than that on disk: checked before anything of that size is allocated, so
    that a header claiming a horizon of 10**12 steps is one line, not a MemoryError."""
    try:
        size = os.stat(path).st_size
    except OSError:
        return
    if count * min_bytes_each > size:
        raise input_error(f"claims {count} {what}, which would need at least {count * min_bytes_each} bytes, "
                          f"but the file holds {size}", path, record, field)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 text atomically (see :func:`write_bytes_atomic`)."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | os.PathLike, obj: Any, indent: int | None = 1) -> Path:
    """Serialise ``obj`` as strict JSON (NaN refused) and write it atomically."""
    return write_text_atomic(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


def check_header(raw: dict, fmt: str, version: int, file: object) -> str:
    """Check the ``format``/``version``/``frame`` keys shared by our file formats; return the frame."""
    from vdrive_eval.types import FRAMES  # noqa: PLC0415

    if raw.get("format") != fmt:
        raise input_error(f"format is {raw.get('format')!r}, expected {fmt!r}", file, field="format")
    if raw.get("version") != version:
        raise input_error(f"version {raw.get('version')!r} is not supported (expected {version})", file, field="version")
    frame = raw.get("frame")
    if frame not in FRAMES:
        raise input_error(f"unknown frame {frame!r}, expected one of {FRAMES}", file, field="frame")
    return frame


# ----------------------------------------------------------------------------- strict numbers

#: how deep a nested list of numbers may be (a trajectory is 2 or 3 levels).
MAX_ARRAY_DEPTH = 32


def _not_real(value: Any, depth: int = 0) -> str | None:
    """Why a nested list / tuple of numbers is not one (a string, a boolean, a complex, None...), or None."""
    if depth > MAX_ARRAY_DEPTH:
        return f"is nested deeper than {MAX_ARRAY_DEPTH} levels"
    if isinstance(value, (list, tuple)):
        types = set(map(type, value))
        if types <= {float}:  # the common case, at C speed
            return None
        if types <= {list} and set(map(type, chain.from_iterable(value))) <= {float}:
            return None
        for v in value:
            why = _not_real(v, depth + 1)
            if why is not None:
                return why
        return None
    if isinstance(value, np.ndarray):
        return _not_real_dtype(value)
    if isinstance(value, (bool, np.bool_)):
        return f"holds the boolean {value!r} where a number belongs"
    if isinstance(value, (int, np.integer)):
        if abs(int(value)) > MAX_JSON_INT:
            return f"holds the integer {str(value)[:30]} which is too large"
        return None
    if isinstance(value, (float, np.floating)):
        return None
    if isinstance(value, (complex, np.complexfloating)):
        return f"holds the complex number {value!r} where a real number belongs"
    if isinstance(value, str):
        return f"holds the string {value[:30]!r} where a number belongs (numbers are not read from strings)"
    if value is None:
        return "contains NaN (null) where a number belongs"
    return f"holds a {type(value).__name__} where a number belongs"


def why_not_real(value: Any) -> str | None:
    """Why ``value`` is not a (nested) list or array of real numbers, as a phrase ("holds the string ..."), or None."""
    return _not_real(value)


def _not_real_dtype(arr: "np.ndarray") -> str | None:
    kind = arr.dtype.kind
    if kind in "fiu":
        return None
    if kind == "b":
        return "is an array of booleans where numbers belong"
    if kind == "c":
        return "is an array of complex numbers where real numbers belong"
    if kind == "O":
        for v in arr.flat:
            why = _not_real(v, 1)
            if why is not None:
                return why
        return None
    return f"is an array of {arr.dtype} where numbers belong"


#: the largest magnitude a position (m) or angle (rad) in our files may have: 1000 km. Anything larger
#: is not a position, and squares of it in the metrics would overflow to infinity.
MAX_ABS_VALUE = 1e6


def check_magnitude(arr: "np.ndarray", file: object = None, record: object = None, field: object = None,
                    limit: float = MAX_ABS_VALUE, unit: str = "m") -> None:
    """InputError when a finite entry of ``arr`` is beyond ``limit`` in magnitude (NaN entries are ignored)."""
    a = np.asarray(arr, dtype=np.float64)
    flat = a.reshape(-1)  # a view for the arrays read (contiguous); blocks keep the temporaries small
    for lo in range(0, flat.size, _CHECK_BLOCK):
        with np.errstate(invalid="ignore"):
            big = np.abs(flat[lo:lo + _CHECK_BLOCK]) > limit
        if big.any():
            where_ = tuple(int(i) for i in np.unravel_index(lo + int(np.argmax(big)), a.shape))
            raise input_error(f"{a[where_]:g} at {list(where_)} is beyond +/-{limit:g} {unit}: not a plausible value",
                              file, record, field)


#: elements per block of the whole-array checks (8 MB of float64 temporaries at most).
_CHECK_BLOCK = 1 << 20


def real_array(value: Any, file: object = None, record: object = None, field: object = None):
    """``value`` (nested lists, tuples or a numpy array of real numbers) as a float64 array.

    Strings ("4.6"), booleans, complex numbers, None and other objects are refused with an
    InputError naming file, record and field, never converted; so are integers beyond int64 and
    ragged nesting. Non-finite values are left for the caller to judge.
    """
    why = _not_real(value)
    if why is not None:
        raise input_error(why, file, record, field)
    try:
        with np.errstate(over="raise", invalid="raise"):
            return np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError, FloatingPointError) as exc:
        raise input_error(f"is not a regular array of numbers ({exc})", file, record, field) from None


# ----------------------------------------------------------------------------- content hashes

#: sha256 of the files hashed in this process, by what ``os.stat`` said of them before they were read
#: (and said again after): a run hashes its big ground truth once, for the cache and the manifest both.
_DIGESTS: dict[tuple, str] = {}


def stat_key(path: str | os.PathLike) -> tuple | None:
    """What identifies a file's present content to :func:`file_sha256` (None when it cannot be stat'ed):
    its real path, size, modification and change times (ns), inode and device."""
    try:
        st = os.stat(path)
        return (os.path.realpath(path), st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev)
    except OSError:
        return None


def remember_sha256(path: str | os.PathLike, key: tuple | None, digest: str) -> None:
    """Keep ``digest`` as the sha256 of ``path`` when the file is still as ``key`` (taken before it was
    read) says: a file that changed while it was read is not remembered."""
    if key is not None and stat_key(path) == key:
        _DIGESTS[key] = digest


def file_sha256(path: str | os.PathLike) -> str:
    """sha256 of a file's bytes (what ``sha256sum`` prints), hashed once per content in a process."""
    import hashlib  # noqa: PLC0415

    key = stat_key(path)
    if key is not None and key in _DIGESTS:
        return _DIGESTS[key]
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(4 << 20), b""):
            h.update(block)
    digest = h.hexdigest()
    remember_sha256(path, key, digest)
    return digest


# ----------------------------------------------------------------------------- .npz archives

#: a .npz may inflate to at most this many times its size on disk (beyond a floor of NPZ_FLOOR_BYTES):
#: float arrays compress 2-10x, whole files of ground truth 3-20x; a zip bomb of zeros claims ~1000x.
NPZ_MAX_RATIO = 200
NPZ_FLOOR_BYTES = 64 * 2**20


def read_npz(path: str | os.PathLike, required: tuple[str, ...], optional: tuple[str, ...] = (),
             what: str = "a .npz file") -> dict[str, np.ndarray]:
    """The arrays ``required`` (and those of ``optional`` that are present) of a numpy ``.npz`` archive.

    Refused with one InputError naming the file: a file that is not a zip archive, a truncated or
    corrupt one (bad CRC, short data), an empty one, a missing array (named), an array of Python
    objects (never unpickled), an archive that would inflate beyond ``NPZ_MAX_RATIO`` times its size,
    and an array whose header claims more data than its member holds (checked before allocating).
    """
    import zipfile  # noqa: PLC0415
    import zlib  # noqa: PLC0415

    path = require_file(path, what)
    size = path.stat().st_size
    try:
        with zipfile.ZipFile(path) as zf:
            infos = {i.filename: i for i in zf.infolist()}
            if not infos:
                raise input_error(f"not {what}: the archive is empty", path)
            declared = sum(i.file_size for i in infos.values())
            if declared > max(NPZ_FLOOR_BYTES, NPZ_MAX_RATIO * size):
                raise input_error(f"would inflate to {declared} bytes from {size} on disk (over "
                                  f"{NPZ_MAX_RATIO}x); refusing to unpack it", path)
            out = {}
            for name in required + tuple(optional):
                info = infos.get(name + ".npy")
                if info is None:
                    if name in required:
                        have = ", ".join(sorted(k.removesuffix(".npy") for k in infos)[:12])
                        raise input_error(f"not {what}: it has no array '{name}' (it holds: {have or 'nothing'})",
                                          path)
                    continue
                out[name] = _read_npy_member(zf, info, path, name)
    except zipfile.BadZipFile as exc:
        raise input_error(f"not {what}: not a readable zip archive ({exc})", path) from None
    except (EOFError, zlib.error, OSError) as exc:
        raise input_error(f"not {what}: truncated or corrupt ({type(exc).__name__}: {exc})", path) from None
    return out


def _read_npy_member(zf: Any, info: Any, path: Path, name: str) -> np.ndarray:
    import zipfile  # noqa: PLC0415

    stored = _read_stored(zf, info, path, name)
    if stored is not None:
        return stored
    with zf.open(info) as fh:
        shape, fortran, dtype, need = _npy_header(fh, info, path, name)
        data = bytearray(need)  # writable, so the array needs no copy
        got = 0
        try:
            view = memoryview(data)
            while got < need:
                n = fh.readinto(view[got:])
                if not n:
                    break
                got += n
        except zipfile.BadZipFile as exc:  # a bad CRC surfaces while reading
            raise input_error(f"array '{name}' is corrupt ({exc})", path) from None
    if got != need:
        raise input_error(f"array '{name}' is truncated ({got} of {need} bytes)", path)
    arr = np.frombuffer(data, dtype=dtype)
    return arr.reshape(shape[::-1]).transpose() if fortran else arr.reshape(shape)


def _npy_header(fh: Any, info: Any, path: Path, name: str) -> tuple[tuple, bool, np.dtype, int]:
    """(shape, Fortran order, dtype, data bytes) of the .npy header ``fh`` starts with, checked: a valid
    header, no Python objects, no more data claimed than the member holds (before anything is allocated)."""
    fmt = np.lib.format
    try:
        version = fmt.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fh)
        else:
            shape, fortran, dtype = fmt.read_array_header_2_0(fh)
    except (ValueError, EOFError, SyntaxError, TypeError) as exc:
        raise input_error(f"array '{name}' has no valid .npy header ({exc})", path) from None
    if dtype.hasobject:
        raise input_error(f"array '{name}' holds Python objects, which are never unpickled", path)
    need = dtype.itemsize * math.prod(shape)
    if need > info.file_size:
        raise input_error(f"array '{name}' claims shape {shape} of {dtype} ({need} bytes) but its "
                          f"member holds {info.file_size} bytes", path)
    return shape, fortran, dtype, need


#: the fixed part of a zip archive's local file header (signature ... extra field length)
_LOCAL_HEADER = 30
#: the most of a stored member's start searched for its .npy header (a version-1.0 header is shorter)
_NPY_HEAD_MAX = 1 << 16


def _read_stored(zf: Any, info: Any, path: Path, name: str) -> np.ndarray | None:
    """A member stored without compression (as ``np.savez`` writes them) read in one piece straight
    into the array's buffer, its CRC-32 checked over the whole member as zipfile does: a third of the
    time of zipfile's chunked read and copy. None when the member is not plainly stored (compressed,
    encrypted, an odd local header): the caller reads it through zipfile."""
    import io  # noqa: PLC0415
    import struct  # noqa: PLC0415
    import zipfile  # noqa: PLC0415
    import zlib  # noqa: PLC0415

    if info.compress_type != zipfile.ZIP_STORED or info.flag_bits & 0x1 or info.file_size != info.compress_size:
        return None
    fh = zf.fp
    fh.seek(info.header_offset)
    local = fh.read(_LOCAL_HEADER)
    if len(local) != _LOCAL_HEADER or local[:4] != b"PK\x03\x04":
        return None
    name_len, extra_len = struct.unpack("<HH", local[26:30])
    start = info.header_offset + _LOCAL_HEADER + name_len + extra_len
    if start + info.file_size > fh.seek(0, 2):  # never allocated beyond what the file holds
        raise input_error(f"array '{name}' is truncated (its member runs past the end of the file)", path)
    fh.seek(start)
    data = bytearray(info.file_size)
    got = fh.readinto(data)
    if got != info.file_size:
        raise input_error(f"array '{name}' is truncated ({got} of {info.file_size} bytes)", path)
    if zlib.crc32(data) != info.CRC:
        raise input_error(f"array '{name}' is corrupt (Bad CRC-32 for file {info.filename!r})", path)
    head = io.BytesIO(bytes(memoryview(data)[:_NPY_HEAD_MAX]))
    shape, fortran, dtype, need = _npy_header(head, info, path, name)
    start = head.tell()
    if need > info.file_size - start:
        raise input_error(f"array '{name}' is truncated ({info.file_size - start} of {need} bytes)", path)
    arr = np.frombuffer(data, dtype=dtype, count=math.prod(shape), offset=start)
    return arr.reshape(shape[::-1]).transpose() if fortran else arr.reshape(shape)
