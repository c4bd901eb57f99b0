"""The ``.npz`` reader takes a member stored without compression in one read, straight into the array's
buffer (:func:`vdrive_eval.io.files._read_stored`): the same arrays as ``np.load``, a compressed
member read through zipfile, and a damaged stored member refused as zipfile would refuse it."""

from __future__ import annotations

import struct
import zlib
import zipfile

import numpy as np
import pytest

from vdrive_eval.errors import InputError
from vdrive_eval.io import files

ARRAYS = {"f": np.arange(12.0).reshape(3, 4), "u": np.array(["ab", "cde"]), "b": np.frombuffer(b"xyz", np.uint8),
          "i": np.arange(5, dtype=np.int32), "empty": np.zeros((0, 3)), "fortran": np.asfortranarray(np.eye(3)[:, :2])}


@pytest.mark.parametrize("save", [np.savez, np.savez_compressed])
def test_stored_and_compressed_members_read_as_np_load(tmp_path, save, monkeypatch):
    p = tmp_path / "a.npz"
    save(p, **ARRAYS)
    calls = []
    real = files._read_stored
    monkeypatch.setattr(files, "_read_stored", lambda *a: calls.append(real(*a)) or calls[-1])
    got = files.read_npz(p, tuple(ARRAYS))
    with np.load(p) as want:
        for k, v in ARRAYS.items():
            assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape and np.array_equal(got[k], v), k
    # the one-read path takes every stored member and none of the compressed ones
    assert [c is not None for c in calls] == [save is np.savez] * len(ARRAYS)
    assert got["f"].flags.writeable


def _member_data_offset(path, member: str) -> int:
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(member)
    raw = path.read_bytes()
    name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26:info.header_offset + 30])
    return info.header_offset + 30 + name_len + extra_len


def test_a_flipped_byte_in_a_stored_member_is_a_bad_crc(tmp_path):
    p = tmp_path / "a.npz"
    np.savez(p, **ARRAYS)
    raw = bytearray(p.read_bytes())
    raw[_member_data_offset(p, "f.npy") + 128 + 17] ^= 0x01  # inside the data, past the 128-byte .npy header
    p.write_bytes(bytes(raw))
    with pytest.raises(InputError, match=r"array 'f' is corrupt \(Bad CRC-32 for file 'f.npy'\)"):
        files.read_npz(p, ("f",))
    assert files.read_npz(p, ("i",))["i"].tolist() == list(range(5))  # the other members are fine


def test_a_member_running_past_the_end_is_truncated(tmp_path):
    """A central directory that claims more than the file holds is refused before anything is allocated."""
    p = tmp_path / "a.npz"
    np.savez(p, big=np.zeros(1000))
    with zipfile.ZipFile(p) as z:
        info = z.getinfo("big.npy")
    raw = bytearray(p.read_bytes())
    central = raw.rindex(b"PK\x01\x02")
    for off in (20, 24):  # compressed and uncompressed size in the central directory entry
        raw[central + off:central + off + 4] = struct.pack("<I", info.file_size + 10**6)
    p.write_bytes(bytes(raw))
    with pytest.raises(InputError, match="array 'big' is truncated"):
        files.read_npz(p, ("big",))


def test_a_header_claiming_more_than_its_member_is_refused(tmp_path):
    p = tmp_path / "a.npz"
    np.savez(p, a=np.zeros(4))
    raw = bytearray(p.read_bytes())
    at = raw.index(b"'shape': (4,)")
    raw[at:at + 13] = b"'shape': (9,)"
    p.write_bytes(bytes(raw))
    # the header edit breaks the CRC first: with the CRC set right, the shape is what is refused
    with zipfile.ZipFile(p) as z:
        info = z.getinfo("a.npy")
    start = _member_data_offset(p, "a.npy")
    crc = struct.pack("<I", zlib.crc32(bytes(raw[start:start + info.file_size])))
    raw[info.header_offset + 14:info.header_offset + 18] = crc
    central = raw.rindex(b"PK\x01\x02")
    raw[central + 16:central + 20] = crc
    p.write_bytes(bytes(raw))
    with pytest.raises(InputError, match=r"array 'a' is truncated \(32 of 72 bytes\)"):
        files.read_npz(p, ("a",))
