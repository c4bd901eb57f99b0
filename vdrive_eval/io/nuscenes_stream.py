"""Low-memory parts of ``gt build``: big nuScenes tables read a batch of records at a time, the
annotation table held as columns, and the ground truth written sample by sample.

- :func:`iter_records` yields the records of a JSON list file in batches, parsed with the standard
  library's scanner a window at a time (:class:`vdrive_eval.io.gt_stream._Reader`), so that the
  Python objects of the whole table never exist at once. Anything it does not take as plainly
  well-formed (malformed JSON, a BOM, UTF-16, a byte that is not UTF-8, a number the strict reader's
  hooks check, data after the list) sends it to :func:`vdrive_eval.io.files.read_json` for the rest,
  which gives the one error message the strict reader gives (or, when the file is fine after all, the
  records not yet given).
- :class:`Annotations`: ``sample_annotation.json`` as numpy columns (sample row, instance id,
  translation, size, rotation, point counts, the record tokens as one UTF-8 blob); every record is
  checked as the whole-table reader checks it (a string ``token``, then
  :func:`vdrive_eval.io.nuscenes_schema.check_table`), and when a batch fails a check the whole table
  is read and checked the old way, so that the error names the same record and field.
- :func:`write_json` writes the ground truth's JSON one sample line at a time (each encoded by
  :func:`sample_line` where its record was built): the very bytes of
  :func:`vdrive_eval.io.nuscenes.groundtruth_text`. :func:`write_npz` converts every ``CHUNK_SAMPLES``
  samples with the strict :func:`vdrive_eval.io.groundtruth.groundtruth_from_dict`, keeps only their
  arrays and record text, and writes the archive member by member, chunk by chunk (the members, their
  order and their bytes are those of :func:`vdrive_eval.io.groundtruth.save_groundtruth_npz`; a zip
  entry's time stamp is the time of writing either way). Both write a temporary file beside the
  output and rename it (:func:`vdrive_eval.io.files.write_bytes_atomic`'s conventions).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, NamedTuple

import numpy as np

from vdrive_eval.errors import InputError, input_error
from vdrive_eval.io.files import atomic_output
from vdrive_eval.io.gt_npz import _ARRAYS, record_parts
from vdrive_eval.io.json_fast import dumps_compact

#: records per batch of a streamed table.
BATCH_RECORDS = 8192
#: samples per strict conversion when writing the compact form (any value gives the same file).
CHUNK_SAMPLES = 512
#: bytes buffered by the JSON writer.
WRITE_BUFFER = 1 << 20


# --------------------------------------------------------------------------------------- reading


def iter_records(path: Path, batch: int | None = None) -> Iterator[list]:
    """The records of the JSON list in ``path``, ``batch`` at a time (see the module docstring).

    Raises InputError as :func:`vdrive_eval.io.files.read_json` does, and for a file that is not a list.
    """
    from vdrive_eval.io.gt_stream import _Fallback, _Reader, collector_paused  # noqa: PLC0415

    batch = batch or BATCH_RECORDS
    done = 0
    try:
        with collector_paused(), open(path, "rb") as fh:
            r = _Reader(fh, None)
            r.lines = False  # one value at a time with the standard scanner, however the file is laid out
            r.expect("[")
            if r.peek() == "]":
                r.pos += 1
            else:
                out: list = []
                while True:
                    many = r.objects()  # the window's whole records at once, else one value
                    if many is None:
                        out.append(r.value())
                    else:
                        out += many
                    sep = r.peek()
                    r.pos += 1
                    if sep not in (",", "]"):
                        raise _Fallback("list")
                    if sep == "]":
                        r.skip_ws()
                        if r.pos < len(r.buf):
                            raise _Fallback("extra data")
                    while len(out) >= batch or (sep == "]" and out):
                        piece, out = out[:batch], out[batch:]
                        yield piece
                        done += len(piece)
                    if sep == "]":
                        break
            r.skip_ws()
            if r.pos < len(r.buf):
                raise _Fallback("extra data")
            return
    except (_Fallback, ValueError, RecursionError):  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        pass
    from vdrive_eval.io.files import read_json  # noqa: PLC0415

    rows = read_json(path)
    if not isinstance(rows, list):
        raise input_error(f"expected a JSON list of records, got {type(rows).__name__}", path)
    for i in range(done, len(rows), batch):
        yield rows[i:i + batch]


def check_records(name: str, rows: list, path: Path, first: int = 0) -> None:
    """The whole-table reader's checks of ``rows`` (records ``first`` on): a string ``token``, then the
    field types of :func:`vdrive_eval.io.nuscenes_schema.check_table`."""
    from vdrive_eval.io.nuscenes_schema import check_table  # noqa: PLC0415

    for i, rec in enumerate(rows):
        if not isinstance(rec, dict) or not isinstance(rec.get("token"), str):
            raise input_error("record without a string 'token'", path, f"record #{first + i}", "token")
    check_table(name, rows, path)


_VECTORS = (("translation", 3), ("size", 3), ("rotation", 4))
_COUNTS = ("num_lidar_pts", "num_radar_pts")


class Annotations:
    """``sample_annotation.json`` as columns, one row per record in file order (module docstring).

    ``sample``: row of the record's sample in ``sample_ids`` (-1: missing or unknown ``sample_token``);
    ``instance``: index into ``instance_tokens`` (-1: no ``instance_token``); ``vectors[name]``
    [A, n] float64 and ``missing[name]`` [A] bool (None when no record lacks it); ``counts[name]`` [A]
    int64 with ``has_count[name]`` [A] bool (both None when no record has the field).
    """

    def __init__(self, path: Path, sample_ids: dict[str, int]):
        self.path = path
        self.sample_ids = sample_ids
        self.instance_tokens: list[str] = []
        self._instance_id: dict[str, int] = {}
        self.first_bad_sample: tuple[str, bool, Any] | None = None  # (token, has the field, value)
        self._parts: dict[str, list] = {k: [] for k in ("sample", "instance", "blob", "lengths")}
        for name, _ in _VECTORS:
            self._parts[name] = []
            self._parts["missing:" + name] = []
        for name in _COUNTS:
            self._parts[name] = []
            self._parts["has:" + name] = []
        self.n = 0

    @classmethod
    def read(cls, path: Path, sample_ids: dict[str, int]) -> "Annotations":
        """Read and check ``path``; every check error is the whole-table reader's own."""
        out = cls(path, sample_ids)
        try:
            for rows in iter_records(path):
                check_records("sample_annotation", rows, path, out.n)
                out._add(rows)
        except InputError:
            # name the record the whole-table reader names (its checks run field by field over all records)
            from vdrive_eval.io.files import read_json  # noqa: PLC0415

            rows = read_json(path)
            if not isinstance(rows, list):
                raise input_error(f"expected a JSON list of records, got {type(rows).__name__}", path) from None
            check_records("sample_annotation", rows, path)
            raise
        out._finish()
        return out

    @classmethod
    def from_rows(cls, path: Path, rows: list, sample_ids: dict[str, int]) -> "Annotations":
        """Columns of records already read and checked (tests; small tables)."""
        out = cls(path, sample_ids)
        out._add(rows)
        out._finish()
        return out

    def _add(self, rows: list) -> None:
        p, n = self._parts, len(rows)
        ids = self.sample_ids
        samples = [r.get("sample_token") for r in rows]  # check_table: a string when present
        sid = np.fromiter((ids.get(s, -1) for s in samples), dtype=np.int64, count=n)
        if self.first_bad_sample is None and (sid < 0).any():
            j = int(np.argmax(sid < 0))
            self.first_bad_sample = (rows[j]["token"], "sample_token" in rows[j], samples[j])
        p["sample"].append(sid)
        inst_id, tokens = self._instance_id, self.instance_tokens
        inst = np.empty(n, dtype=np.int64)
        for j, r in enumerate(rows):
            v = r.get("instance_token")
            if v is None:
                inst[j] = -1
                continue
            i = inst_id.get(v)
            if i is None:
                i = inst_id[v] = len(tokens)
                tokens.append(v)
            inst[j] = i
        p["instance"].append(inst)
        enc = [r["token"].encode("utf-8", "surrogatepass") for r in rows]
        p["blob"].append(b"".join(enc))
        p["lengths"].append(np.fromiter(map(len, enc), dtype=np.int64, count=n))
        for name, k in _VECTORS:
            vals = [r.get(name) for r in rows]
            miss = np.fromiter((v is None for v in vals), dtype=bool, count=n)
            if miss.any():
                nan = [np.nan] * k
                vals = [nan if v is None else v for v in vals]
            # check_table: lists of k real numbers (no booleans), finite, |x| <= 1e7
            p[name].append(np.array(vals, dtype=np.float64).reshape(n, k))
            p["missing:" + name].append(miss)
        for name in _COUNTS:
            vals = [r.get(name) for r in rows]
            has = np.fromiter((v is not None for v in vals), dtype=bool, count=n)
            p[name].append(np.array([0 if v is None else v for v in vals], dtype=np.int64).reshape(n))
            p["has:" + name].append(has)
        self.n += n

    def _finish(self) -> None:
        p = self._parts
        cat = lambda k, dt: np.concatenate(p[k]) if p[k] else np.zeros(0, dt)  # noqa: E731
        self.sample = cat("sample", np.int64)
        self.instance = cat("instance", np.int64)
        self._blob = b"".join(p["blob"])
        self._offsets = np.concatenate([[0], np.cumsum(cat("lengths", np.int64))]).astype(np.int64)
        self.vectors = {name: np.concatenate(p[name]).reshape(-1, k) if p[name] else np.zeros((0, k))
                        for name, k in _VECTORS}
        self.missing = {}
        for name, _ in _VECTORS:
            m = cat("missing:" + name, bool)
            self.missing[name] = m if m.any() else None
        self.counts, self.has_count = {}, {}
        for name in _COUNTS:
            has = cat("has:" + name, bool)
            self.has_count[name] = has if has.any() else None
            self.counts[name] = cat(name, np.int64) if has.any() else None
        self._parts = {}
        # rows of each sample, in file order: a stable sort by sample row
        order = np.argsort(self.sample, kind="stable")
        self._order = order
        self._starts = np.searchsorted(self.sample[order], np.arange(len(self.sample_ids) + 1)).astype(np.int64)

    def token(self, i: int) -> str:
        """The ``token`` of record ``i``."""
        return self._blob[self._offsets[i]:self._offsets[i + 1]].decode("utf-8", "surrogatepass")

    def rows_of(self, sample_token: str) -> np.ndarray:
        """Record rows of the sample (file order); empty when none refers to it."""
        s = self.sample_ids.get(sample_token)
        if s is None:
            return np.zeros(0, dtype=np.int64)
        return self._order[self._starts[s]:self._starts[s + 1]]

    def check_sample_refs(self) -> None:
        """InputError for the first record (file order) whose ``sample_token`` is missing or unknown."""
        if self.first_bad_sample is None:
            return
        tok, has, value = self.first_bad_sample
        rec = f"sample_annotation {tok!r}"
        if not has:
            raise input_error("missing field", self.path, rec, "sample_token")
        raise input_error(f"refers to {value!r}, which is not in sample.json", self.path, rec, "sample_token")

    def vector(self, name: str, rows: np.ndarray) -> np.ndarray:
        """Field ``name`` of ``rows`` [len(rows), n]; InputError for the first of them without it."""
        miss = self.missing[name]
        if miss is not None and miss[rows].any():
            j = int(rows[int(np.argmax(miss[rows]))])
            raise input_error("missing field", self.path, f"sample_annotation {self.token(j)!r}", name)
        return self.vectors[name][rows]

    def point_counts(self, name: str, rows: np.ndarray) -> list[int] | None:
        """``name`` of ``rows``, or None when none of them has the field; InputError for the first one
        without it or with a negative count when some have it."""
        has = self.has_count[name]
        if has is None or not has[rows].any():
            return None
        vals = self.counts[name][rows]
        bad = ~has[rows] | (vals < 0)
        if bad.any():
            j = int(np.argmax(bad))
            v = int(vals[j]) if has[rows][j] else None
            raise input_error(f"expected a non-negative integer, got {v!r}", self.path,
                              f"sample_annotation {self.token(int(rows[j]))!r}", name)
        return vals.tolist()


# --------------------------------------------------------------------------------------- writing


class Counts:
    """What was written: samples, agent entries and the scenes seen (for the command's summary)."""

    def __init__(self) -> None:
        self.samples, self.agents, self.scenes = 0, 0, set()

    def add_line(self, line: "SampleLine") -> None:
        self.samples += 1
        self.agents += line.agents
        self.scenes.add(line.scene)


class SampleLine(NamedTuple):
    """A sample record's line of the JSON ground truth (:func:`sample_line`), with what :class:`Counts` counts."""

    text: bytes
    agents: int
    scene: Any


def sample_line(s: dict[str, Any]) -> SampleLine:
    """The line ``groundtruth_text`` writes for the sample record ``s`` (strict JSON, UTF-8), encoded where
    the record was built (a ``gt build --jobs`` worker), so that the writer only writes bytes."""
    # json.dumps' bytes (the records' floats are finite: nuscenes._round checks each one it writes)
    return SampleLine(dumps_compact(s), len(s.get("agents", ())), s.get("scene"))


def write_json(path: str | os.PathLike, head: dict[str, Any], lines: Iterable[SampleLine]) -> Counts:
    """Write the ground truth ``head`` + the sample lines as :func:`vdrive_eval.io.nuscenes.groundtruth_text`
    does (strict JSON, one sample per line; each line from :func:`sample_line`), one sample at a time,
    atomically."""
    counts = Counts()
    head_text = json.dumps(head, separators=(",", ":"), allow_nan=False)
    it = iter(lines)
    try:
        with atomic_output(path, WRITE_BUFFER) as fh:
            fh.write((head_text[:-1] + ',"samples":[\n').encode("utf-8"))
            sep = b""
            for line in it:
                fh.write(sep + line.text)
                sep = b",\n"
                counts.add_line(line)
            fh.write(b"\n]}\n")
    finally:
        _close(it)
    return counts


def _close(it: Any) -> None:
    """End a generator the writer stops reading (its worker pool, if any, with it)."""
    close = getattr(it, "close", None)
    if close is not None:
        close()


class Chunk(NamedTuple):
    """Consecutive sample records converted for the compact form (:func:`convert_chunk`): their arrays,
    their records' JSON without the agents and their maps' text (``record_parts``), their tokens, whether
    they hold point counts (None: no agent), the ground-truth version, and what :class:`Counts` counts."""

    arrays: dict[str, np.ndarray]
    records: list[bytes]
    maps: list[bytes]
    tokens: list[str]
    counted: bool | None
    version: int
    agents: int
    scenes: list[Any]


def convert_chunk(head: dict[str, Any], samples: list[dict[str, Any]], source: str) -> Chunk:
    """``samples`` converted with the strict :func:`vdrive_eval.io.groundtruth.groundtruth_from_dict`
    (which raises InputError for what it refuses), kept as :class:`Chunk` (agent rows numbered from 0)."""
    from vdrive_eval.io.groundtruth import groundtruth_from_dict  # noqa: PLC0415

    gt = groundtruth_from_dict({**head, "samples": samples}, source)
    arrays = {k: np.asarray(getattr(gt, k)) for k in _ARRAYS}
    if gt.has_point_counts:
        arrays["agent_lidar_pts"] = gt.agent_lidar_pts
        arrays["agent_radar_pts"] = gt.agent_radar_pts
    records, maps = [], []
    # the records without their agents and their maps apart, as save_groundtruth_npz writes them
    for s in gt.samples:
        rec, text = record_parts(s, gt.version)
        records.append(rec)
        maps.append(text)
    return Chunk(arrays, records, maps, gt.tokens.tolist(), gt.has_point_counts if len(gt.agent_sample) else None,
                 gt.version, sum(len(s.get("agents", ())) for s in samples), [s.get("scene") for s in samples])


def write_npz(path: str | os.PathLike, head: dict[str, Any], samples: Iterable[dict[str, Any]],
              whole: Callable[[], dict[str, Any]], chunk: int | None = None) -> Counts:
    """Write the compact form of the ground truth ``head`` + ``samples``: the file
    ``save_groundtruth_npz(groundtruth_from_dict(gt, str(path)), path)`` writes, built chunk by chunk.

    ``whole()`` gives the whole ground-truth dict; it is called only when a chunk is refused (or two
    chunks disagree: a token in both, point counts in one only), to raise the error the conversion of
    the whole ground truth raises."""
    chunk = chunk or CHUNK_SAMPLES
    source = str(path)

    def chunks() -> Iterator[Chunk | InputError]:
        buf: list[dict[str, Any]] = []
        given = False
        it = iter(samples)
        try:
            for s in it:
                buf.append(s)
                if len(buf) >= chunk:
                    yield chunk_or_error(head, buf, source)
                    buf, given = [], True
            if buf or not given:
                yield chunk_or_error(head, buf, source)  # no samples at all: the conversion names the problem
        finally:
            _close(it)

    return write_npz_chunks(path, head, chunks(), whole)


def chunk_or_error(head: dict[str, Any], samples: list[dict[str, Any]], source: str) -> Chunk | InputError:
    """:func:`convert_chunk`, or the InputError it raises (returned: the writer decides what to raise)."""
    try:
        return convert_chunk(head, samples, source)
    except InputError as exc:
        return exc


def write_npz_chunks(path: str | os.PathLike, head: dict[str, Any], chunks: Iterable[Chunk | InputError],
                     whole: Callable[[], dict[str, Any]]) -> Counts:
    """Write the compact form from the converted chunks of consecutive samples, in order (each a
    :class:`Chunk`, or the InputError its conversion raised: the error of the whole conversion is
    raised); ``whole`` as :func:`write_npz`'s. Any cut of the samples into chunks gives the same file."""
    from vdrive_eval.io.groundtruth import groundtruth_from_dict  # noqa: PLC0415

    source = str(path)
    counts = Counts()
    parts: list[dict[str, np.ndarray]] = []
    records: list[bytes] = []
    maps: list[bytes] = []

    tokens: set[str] = set()
    counted: bool | None = None
    version = None
    n_before = 0
    it = iter(chunks)

    def refused(exc: Exception | None) -> InputError:
        _close(it)  # the producer's workers end before the whole conversion runs
        groundtruth_from_dict(whole(), source)  # raises the whole conversion's error
        return exc if exc is not None else input_error("the chunked conversion disagrees with the whole", source)

    try:
        for c in it:
            if isinstance(c, InputError):
                raise refused(c) from None
            if tokens.intersection(c.tokens):
                raise refused(None)
            tokens.update(c.tokens)
            if c.counted is not None:  # point counts in every chunk with agents, or in none
                if counted is None:
                    counted = c.counted
                elif counted != c.counted:
                    raise refused(None)
            version = c.version
            arrays = dict(c.arrays)
            arrays["agent_sample"] = arrays["agent_sample"] + n_before
            n_before += len(arrays["tokens"])
            parts.append(arrays)
            records += c.records
            maps += c.maps
            counts.samples += len(c.records)
            counts.agents += c.agents
            counts.scenes.update(c.scenes)
    finally:
        _close(it)
    _write_archive(path, head, version, parts, records, maps, bool(counted))
    return counts


def _write_archive(path: str | os.PathLike, head: dict[str, Any], version: int, parts: list[dict[str, np.ndarray]],
                   records: list[bytes], maps: list[bytes], counted: bool) -> None:
    """The members of :func:`vdrive_eval.io.groundtruth.save_groundtruth_npz`, in its order, each
    written from the chunks' pieces (the coded strings numbered over all the chunks, in turn)."""
    import zipfile  # noqa: PLC0415

    from vdrive_eval.io.gt_npz import StringCoder, member_names, npz_header  # noqa: PLC0415

    header = npz_header(head["frame"], head["dt_s"], head["horizon"], head["ego"]["length_m"],
                        head["ego"]["width_m"], version)
    text_fields = ("tokens", "scenes", "commands")
    with atomic_output(path, WRITE_BUFFER) as fh:
        zf = zipfile.ZipFile(fh, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True)
        try:
            head_arr = np.array(json.dumps(header))
            _member(zf, "header", head_arr.dtype, head_arr.shape, [head_arr])
            n_bytes = sum(map(len, records)) + max(len(records) - 1, 0) + 2
            _member(zf, "records", np.dtype(np.uint8), (n_bytes,), _record_text(records))
            records.clear()
            ends = np.cumsum([len(m) for m in maps], dtype=np.int64)
            _member(zf, "maps", np.dtype(np.uint8), (int(ends[-1]) if len(ends) else 0,), maps)
            maps.clear()
            _member(zf, "map_ends", ends.dtype, ends.shape, [ends])
            for name in member_names(counted)[2:]:
                if name.endswith("_names"):
                    continue  # written with its codes, which number them
                if name.endswith("_codes"):
                    field = name.removesuffix("_codes")
                    coder = StringCoder()
                    codes = [coder.codes(p.pop(field)) for p in parts]
                    names = coder.names()
                    _member(zf, field + "_names", names.dtype, names.shape, [names])
                    _member(zf, name, np.dtype(np.int32), (sum(map(len, codes)),), codes)
                    continue
                pieces = [p[name] for p in parts if name in p]
                if name in text_fields:
                    width = max(np.asarray(a).astype(str).dtype.itemsize for a in pieces)
                    dtype = np.dtype(f"<U{width // 4}")
                else:
                    dtype = pieces[0].dtype
                shape = (sum(len(a) for a in pieces),) + pieces[0].shape[1:]
                _member(zf, name, dtype, shape, (np.ascontiguousarray(a.astype(dtype)) for a in pieces))
                for p in parts:
                    p.pop(name, None)
        finally:
            zf.close()


def _record_text(records: list[bytes]) -> Iterator[bytes]:
    """``json.dumps(records, separators=(",", ":"))`` in pieces (a list's items joined by ``,``)."""
    yield b"["
    for i, r in enumerate(records):
        yield r if i == 0 else b"," + r
    yield b"]"


def _member(zf: Any, name: str, dtype: np.dtype, shape: tuple, pieces: Iterable[Any]) -> None:
    """One ``.npy`` member as :func:`numpy.savez` writes it (C order), from consecutive pieces."""
    fmt = np.lib.format
    with zf.open(name + ".npy", "w", force_zip64=True) as fid:
        fmt.write_array_header_1_0(fid, {"descr": fmt.dtype_to_descr(dtype), "fortran_order": False,
                                         "shape": tuple(int(s) for s in shape)})
        for piece in pieces:
            fid.write(piece if isinstance(piece, bytes) else np.asarray(piece).tobytes())
