"""Fast, low-memory reading of a JSON ground truth: a streaming parse in chunks of samples.

:func:`load_json` reads the file a few megabytes at a time, decodes one sample record at a time with
the standard library's JSON scanner, and turns every ``CHUNK_SAMPLES`` records into arrays with the
strict :func:`vdrive_eval.io.groundtruth.groundtruth_from_dict` before reading on, so that the parsed
Python objects of the whole file never exist at once (a 137 MB file parses into about 450 MB of
objects; this reader peaks at a few chunks of them). The collector is paused meanwhile: it would
otherwise walk the young objects again and again.

It is a fast path only: whenever anything is not plainly well-formed (malformed JSON, a field the
validation refuses, a number the strict reader's hooks might refuse, a top-level key after
``samples``, duplicate tokens, ...) it returns ``None`` and the caller reads the file the strict way,
which gives the one error message the project promises. Its result equals the strict reader's,
array for array and record for record (tested).
"""

from __future__ import annotations

import codecs
import dataclasses
import hashlib
import json
import re
from json import scanner
from pathlib import Path
from typing import Any

import numpy as np

from vdrive_eval.io.files import _reject_constant, file_sha256, remember_sha256, stat_key
from vdrive_eval.io.json_fast import _OVERLAP, _orjson_loads, collector_paused, suspect_numbers  # noqa: F401  (their home)
from vdrive_eval.io.groundtruth import shared_strings

#: samples per strict conversion (and per array block); any value gives the same arrays.
CHUNK_SAMPLES = 512
#: bytes read at a time.
READ_BYTES = 4 << 20

_WS = re.compile(r"[ \t\n\r]*")
#: a samples-list line longer than this is not tried with orjson (a file written on one line).
_LINE_MAX = 8 << 20
#: a value is taken only when this many characters follow it in the window (or the file has ended).
_MARGIN = 64


class _Fallback(Exception):
    """Anything the fast path does not handle: read the file the strict way."""


class _Reader:
    """A growing window of the file's text with a JSON value scanner over it."""

    def __init__(self, fh, digest) -> None:
        self.fh, self.digest = fh, digest
        self.decoder = codecs.getincrementaldecoder("utf-8")("strict")
        self.buf, self.pos, self.eof, self.tail = "", 0, False, b""
        self.scan = scanner.make_scanner(json.JSONDecoder(parse_constant=_reject_constant))
        self.want = READ_BYTES
        self.lines, self.misses = _orjson_loads is not None, 0

    def more(self) -> None:
        if self.eof:
            raise _Fallback("truncated")
        data = self.fh.read(self.want)
        if self.digest is not None:
            self.digest.update(data)
        text = self.decoder.decode(data, final=not data)
        if not data:
            self.eof = True
        if suspect_numbers(self.tail + data):
            raise _Fallback("a number the strict reader checks")
        self.tail = data[-_OVERLAP:]
        self.buf = self.buf[self.pos:] + text
        self.pos = 0

    def skip_ws(self) -> None:
        while True:
            self.pos = _WS.match(self.buf, self.pos).end()
            if self.pos < len(self.buf) or self.eof:
                return
            self.more()

    def peek(self) -> str:
        self.skip_ws()
        return self.buf[self.pos] if self.pos < len(self.buf) else ""

    def expect(self, ch: str) -> None:
        if self.peek() != ch:
            raise _Fallback(f"expected {ch!r}")
        self.pos += 1

    def element(self) -> Any:
        """The next element of the samples list: with orjson (when installed) when the element is a
        line of its own, as ``vdrive-eval gt build`` writes them, else :meth:`value`."""
        if self.lines:
            self.skip_ws()
            nl = self.buf.find("\n", self.pos)
            while nl < 0 and not self.eof and len(self.buf) - self.pos < _LINE_MAX:
                self.want = max(READ_BYTES, len(self.buf) - self.pos)
                self.more()
                nl = self.buf.find("\n", self.pos)
            if nl < 0 or nl - self.pos >= _LINE_MAX:
                self.lines = False  # not one element per line: the standard scanner from here on
                return self.value()
            text = self.buf[self.pos:nl].rstrip()
            if text.endswith(","):
                text = text[:-1].rstrip()
            try:
                obj = _orjson_loads(text)
            except ValueError:  # orjson.JSONDecodeError; e.g. a record over several lines
                obj = None
            if type(obj) is dict:
                self.pos += len(text)
                self.misses = 0
                self.want = READ_BYTES
                return obj
            self.misses += 1
            if self.misses >= 8:
                self.lines = False
        return self.value()

    def objects(self) -> list | None:
        """The whole objects of a list that start at the current position and end in the window, parsed
        at once with orjson (nuScenes' tables: a list of records laid out over many lines), or None
        (the caller reads one value with :meth:`value`, which grows the window).

        The window is cut after the last ``}`` that a ``,`` or ``]`` follows. A cut inside a string or
        inside a nested object leaves a text that is not a list (an unclosed string or object), so it
        is refused, never misread; after 8 refusals this reader stops trying. Whatever orjson refuses
        (NaN, a lone surrogate escape, deep nesting) is read by :meth:`value` as before, and the
        numbers were screened by :meth:`more`, so the objects are those :meth:`value` gives."""
        if _orjson_loads is None or self.misses >= 8:
            return None
        self.skip_ws()
        buf, start = self.buf, self.pos
        hi = len(buf) if self.eof else len(buf) - _MARGIN
        k = buf.rfind("}", start, hi)
        for _ in range(4):
            if k < 0:
                return None
            j = _WS.match(buf, k + 1).end()
            if j < len(buf) and buf[j] in ",]":
                break
            k = buf.rfind("}", start, k)
        else:
            return None
        try:
            items = _orjson_loads("[" + buf[start:k + 1] + "]")
        except ValueError:  # orjson.JSONDecodeError
            items = None
        if items is None:
            self.misses += 1
            return None
        self.pos = k + 1
        return items

    def value(self) -> Any:
        """The JSON value at the current position (the buffer grows until the value is complete)."""
        self.skip_ws()
        while True:
            try:
                obj, end = self.scan(self.buf, self.pos)
                if end + _MARGIN <= len(self.buf) or self.eof:  # a number cut by the read ("0." of "0.5") goes on
                    self.pos = end
                    self.want = READ_BYTES
                    return obj
            except (StopIteration, ValueError):
                if self.eof:
                    raise _Fallback("malformed") from None
            # incomplete: read on, each time at least as much as the window holds (linear overall)
            self.want = max(READ_BYTES, len(self.buf) - self.pos)
            self.more()


def _concat(parts: list, source: str):
    """One GroundTruth from consecutive chunk GroundTruths (agent rows re-indexed); None if unsure."""
    first = parts[0]
    n_before = np.cumsum([0] + [len(p) for p in parts[:-1]])
    sizes = [len(p) for p in parts]  # before the fields are let go
    agent_counts = [len(p.agent_sample) for p in parts]
    out: dict[str, Any] = {}
    for f in dataclasses.fields(first):
        vals = [getattr(p, f.name) for p in parts]
        if len(parts) > 1:
            for p in parts:  # private temporaries: let each field's blocks go once joined (half the peak)
                object.__setattr__(p, f.name, None)
        v0 = vals[0]
        if f.name == "agent_sample":
            out[f.name] = np.concatenate([v + off for v, off in zip(vals, n_before)])
            continue
        if f.name.startswith("agent_") and any(v is None for v in vals) and any(v is not None for v in vals):
            # optional per-agent arrays (point counts): a chunk without agents has none to give
            like = next(v for v in vals if v is not None)
            if not isinstance(like, np.ndarray) or any(v is None and m for v, m in zip(vals, agent_counts)):
                return None
            vals = [np.zeros((0,) + like.shape[1:], like.dtype) if v is None else v for v in vals]
            v0 = vals[0]
        if isinstance(v0, np.ndarray):
            if not all(isinstance(v, np.ndarray) for v in vals):
                return None
            del v0
            out[f.name] = _join(vals)
        elif isinstance(v0, tuple) or (v0 is None and not f.name.startswith("agent_")
                                       and any(isinstance(v, tuple) for v in vals)):
            # per-sample tuples (samples, maps); a chunk without any (None) stands for Nones
            if all(v is None for v in vals):
                out[f.name] = None
            elif not all(v is None or (isinstance(v, tuple) and len(v) == k) for v, k in zip(vals, sizes)):
                return None
            else:
                out[f.name] = tuple(x for v, k in zip(vals, sizes) for x in (v if v is not None else (None,) * k))
        elif v0 is None or isinstance(v0, (str, int, float, bool)):
            if any(v != v0 and not (v is None and v0 is None) for v in vals):
                return None
            out[f.name] = v0
        else:
            return None
    out["source"] = source
    for k in ("agent_category", "agent_instance"):  # one object per name across the chunks too
        if isinstance(out.get(k), np.ndarray) and out[k].dtype == object:
            out[k] = shared_strings(out[k])
    return type(first)(**out)


def _join(vals: list) -> np.ndarray:
    """``np.concatenate(vals)``, each block let go (``vals[i] = None``) as soon as it is copied: the new
    array's pages are only touched as it fills, so the join takes about one copy's memory, not two."""
    first = vals[0]
    if len(vals) == 1:
        return first
    if first.ndim == 0 or any(v.ndim != first.ndim or v.shape[1:] != first.shape[1:] or v.dtype != first.dtype
                              for v in vals):
        return np.concatenate(vals)  # promotes dtypes (or raises) as before
    del first
    out = np.empty((sum(len(v) for v in vals),) + vals[0].shape[1:], dtype=vals[0].dtype)
    lo = 0
    for i in range(len(vals)):
        v, vals[i] = vals[i], None
        out[lo:lo + len(v)] = v
        lo += len(v)
        del v
    return out


def load_json(path: Path, digest=None):
    """The ground truth in the JSON file ``path``, or None when the strict reader must decide.

    ``digest``: a hashlib object updated with every byte read (the content hash for the cache).
    """
    from vdrive_eval.errors import InputError  # noqa: PLC0415
    from vdrive_eval.io.groundtruth import groundtruth_from_dict  # noqa: PLC0415

    source = str(path)
    try:
        with collector_paused(), open(path, "rb") as fh:
            r = _Reader(fh, digest)
            r.expect("{")
            head: dict[str, Any] = {}
            parts, chunk, n = [], [], 0
            after_samples = False
            if r.peek() == "}":
                raise _Fallback("empty object")
            while True:
                key = r.value()
                if not isinstance(key, str) or key in head or after_samples:
                    raise _Fallback("key order")  # duplicates and keys after the samples: strict path
                r.expect(":")
                if key != "samples":
                    head[key] = r.value()
                else:
                    after_samples = True
                    r.expect("[")
                    if r.peek() == "]":
                        raise _Fallback("no samples")
                    while True:
                        chunk.append(r.element())
                        if len(chunk) >= CHUNK_SAMPLES:
                            parts.append(_convert(groundtruth_from_dict, head, chunk, source))
                            n += len(chunk)
                            chunk = []
                        sep = r.peek()
                        r.pos += 1
                        if sep == "]":
                            break
                        if sep != ",":
                            raise _Fallback("samples list")
                    if chunk:
                        parts.append(_convert(groundtruth_from_dict, head, chunk, source))
                        chunk = []
                sep = r.peek()
                r.pos += 1
                if sep == "}":
                    break
                if sep != ",":
                    raise _Fallback("object")
            r.skip_ws()  # reads to the end of the file unless something follows the object
            if r.pos < len(r.buf):
                raise _Fallback("extra data")
            if not parts:
                raise _Fallback("no samples")
            gt = _concat(parts, source)
            if gt is None or len(set(gt.tokens.tolist())) != len(gt):
                return None  # e.g. a token repeated across chunks: the strict path names it
            return gt
    except (_Fallback, InputError, ValueError, RecursionError, MemoryError, OSError, UnicodeDecodeError):
        return None


def _convert(from_dict, head: dict, chunk: list, source: str):
    gt = from_dict({**head, "samples": chunk}, source)
    for s in chunk:  # the arrays hold the agents now; drop the parsed objects
        s.pop("agents", None)
    return gt


# ------------------------------------------------------------------------------------- cache
#
# A compact copy of a large JSON ground truth, so that the second run on the same file costs what the
# ``.npz`` form costs. It lives in a user cache folder (never beside the input, which may be
# read-only or shared) and is named by the SHA-256 of the JSON's bytes and a tag of the reading code
# (a change of either makes it unused: stale copies are never read). The first run writes it from the
# arrays it has just built (the very members ``gt build --out x.npz`` / ``save_groundtruth_npz``
# writes), through a temporary file and an atomic rename, so two processes starting at once each
# finish with a whole file; it is not read back. What the compact form cannot hold (a string with a
# NUL character: numpy's fixed-width strings drop trailing ones) is checked before writing, and such
# a file is simply not cached. A copy that does not read (truncated, bad CRC, not a zip, refused by the
# compact reader's checks) is reported in one line on stderr, removed and written again; a file
# whose content changed since its copy was written gets a one-line notice and a new copy, and its
# old copy is removed.

#: JSON files smaller than this are read directly (they parse in well under a second).
CACHE_MIN_BYTES = 16 << 20


def cache_dir() -> Path | None:
    """``$VDRIVE_EVAL_CACHE_DIR``, else ``$XDG_CACHE_HOME/vdrive-eval`` or ``~/.cache/vdrive-eval``;
    None when ``VDRIVE_EVAL_CACHE=0`` turns the cache off."""
    import os  # noqa: PLC0415

    if os.environ.get("VDRIVE_EVAL_CACHE", "1").strip().lower() in ("0", "off", "false", "no"):
        return None
    if os.environ.get("VDRIVE_EVAL_CACHE_DIR"):
        return Path(os.environ["VDRIVE_EVAL_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "vdrive-eval"


def _code_tag() -> str:
    """Short hash of the code that reads and writes ground truth (a new version never reads an old copy)."""
    from vdrive_eval._version import __version__  # noqa: PLC0415
    from vdrive_eval.io import (  # noqa: PLC0415
        files, groundtruth, gt_fields, gt_json, gt_model, gt_npz, gt_npz_records, json_fast,
    )

    h = hashlib.sha256(__version__.encode() + np.__version__.encode())
    for mod in (files, groundtruth, gt_model, gt_fields, gt_json, gt_npz, gt_npz_records, json_fast):
        h.update(Path(mod.__file__).read_bytes())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()[:12]


def cache_notice(message: str) -> None:
    """One line on stderr about the cache (it never changes a result, so it is not an error)."""
    import sys  # noqa: PLC0415

    print(f"vdrive-eval: {message}", file=sys.stderr, flush=True)


def compact_form_holds(gt: Any) -> bool:
    """Whether the compact form gives back ``gt``'s every value. Its arrays are stored as they are and
    its records as the JSON they were read from; only the string arrays can lose something (a
    fixed-width numpy string drops trailing NUL characters), so a string with a NUL is not cached."""
    for k in ("tokens", "scenes", "commands", "agent_category", "agent_instance"):
        arr = getattr(gt, k, None)
        if not isinstance(arr, np.ndarray) or arr.dtype != object:
            return False
        step = 1 << 16
        for lo in range(0, len(arr), step):
            blk = arr[lo:lo + step].tolist()
            if not all(type(x) is str for x in blk) or "\x00" in "".join(blk):
                return False
    return True


def _source_index(folder: Path, path: Path) -> Path:
    """The small JSON file that records which copy the ground truth at ``path`` last had."""
    try:
        where = str(path.resolve())
    except OSError:
        where = str(path.absolute())
    return folder / f"src-{hashlib.sha256(where.encode('utf-8', 'surrogatepass')).hexdigest()[:24]}.json"


def _read_index(index: Path) -> dict:
    """The index entry (an unreadable or odd one is no entry: {})."""
    try:
        entry = json.loads(index.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return entry if isinstance(entry, dict) else {}


def _indexed_copy(entry: dict, folder: Path) -> Path | None:
    """The copy an index entry names, when it is still there."""
    name = entry.get("copy")
    if not isinstance(name, str) or "/" in name or not name.startswith("gt-") or not name.endswith(".npz"):
        return None
    prev = folder / name
    return prev if prev.is_file() else None


def _unlink(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


def _write_copy(gt: Any, cached: Path) -> None:
    """Write the compact copy of ``gt`` (atomically); a cache that cannot be written is skipped (the
    run goes on with the ground truth it has)."""
    from vdrive_eval.errors import InputError  # noqa: PLC0415
    from vdrive_eval.io import groundtruth  # noqa: PLC0415

    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        groundtruth.save_groundtruth_npz(gt, cached)
    except (InputError, OSError, ValueError):
        pass


def _write_index(index: Path, entry: dict) -> None:
    from vdrive_eval.errors import InputError  # noqa: PLC0415
    from vdrive_eval.io.files import write_text_atomic  # noqa: PLC0415

    try:
        write_text_atomic(index, json.dumps(entry) + "\n")
    except (InputError, OSError, ValueError):
        pass


def load_json_fast(path: Path):
    """The ground truth of JSON ``path`` from the cache or :func:`load_json`; None: read it strictly.

    A file whose size and modification time are those its index entry recorded is hashed first and
    its copy read when there is one; any other is parsed at once, hashed as it is read (one pass), and
    its copy named by the hash of the very bytes parsed (a file changed meanwhile never gets a copy
    under its old content's name)."""
    import zipfile  # noqa: PLC0415
    from dataclasses import replace  # noqa: PLC0415

    from vdrive_eval.errors import InputError  # noqa: PLC0415
    from vdrive_eval.io import groundtruth  # noqa: PLC0415

    folder = cache_dir()
    try:
        st = path.stat()
        big = path.is_file() and st.st_size >= CACHE_MIN_BYTES
    except OSError:
        big = False
    if folder is None or not big:
        return load_json(path)
    tag = _code_tag()
    index = _source_index(folder, path)
    entry = _read_index(index)
    if entry.get("size") == st.st_size and entry.get("mtime_ns") == st.st_mtime_ns:
        try:
            cached = folder / f"gt-{file_sha256(path)}-{tag}.npz"
        except OSError:
            return load_json(path)
        if cached.is_file():
            try:
                return replace(groundtruth.load_groundtruth_npz(cached), source=str(path))
            except (InputError, OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
                reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                cache_notice(f"the cached compact copy of {path} does not read ({reason}); writing it again")
                _unlink(cached)
    digest = hashlib.sha256()
    before = stat_key(path)
    gt = load_json(path, digest=digest)
    if gt is None:
        return None
    remember_sha256(path, before, digest.hexdigest())  # the manifest's hash of the file
    cached = folder / f"gt-{digest.hexdigest()}-{tag}.npz"
    prev = _indexed_copy(entry, folder)
    if prev is not None and prev.name != cached.name and prev.name.endswith(f"-{tag}.npz"):
        cache_notice(f"{path} changed since its cached compact copy was written; writing a new one")
        _unlink(prev)
    if not cached.is_file() and compact_form_holds(gt):
        _write_copy(gt, cached)
    if cached.is_file():
        _write_index(index, {"file": str(path), "copy": cached.name, "size": st.st_size, "mtime_ns": st.st_mtime_ns})
    return gt
