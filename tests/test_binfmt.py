"""trajectory.bin: round trips, a damaged file is refused, .bin -> .json -> .bin."""

import json
import struct
import zlib

import numpy as np
import pytest

from elltio.export.firmware.binfmt import HEADER_SIZE, MAGIC, from_bytes, read_bin, tables_from_json, tables_to_json, to_bytes
from elltio.export.errors import TableFormatError
from elltio.export.routine.motion import motion_limits
from elltio.export.routine.build import build_routine
from elltio.export.firmware.tables import build_tables
from elltio.fitting.model import PAPER_EXERCISES


@pytest.fixture(scope="module")
def tables():
    routine = build_routine(PAPER_EXERCISES["exercise2"], motion_limits(), repetitions=3, sets=2, rest_s=4.0)
    return build_tables(routine, 1000)[0]


def _same(a, b):
    assert a.joints == b.joints and a.table_rate_hz == b.table_rate_hz and a.control_rate_hz == b.control_rate_hz
    assert a.scales == b.scales and a.structure == b.structure
    assert np.array_equal(a.data, b.data) and np.array_equal(a.segments, b.segments)


def test_round_trip_keeps_everything(tables, tmp_path):
    blob = to_bytes(tables)
    assert blob[:8] == MAGIC
    assert len(blob) == HEADER_SIZE + 16 * len(tables.segments) + 2 * tables.data.size + 4
    assert struct.unpack("<I", blob[-4:])[0] == zlib.crc32(blob[:-4])
    path = tmp_path / "trajectory.bin"
    path.write_bytes(blob)
    back = read_bin(path)
    _same(back, tables)
    assert back.structure == {"sets": 2, "repetitions_per_set": 3, "rest_ticks": 4000}
    assert back.total_ticks == tables.total_ticks


def test_bin_to_json_to_bin_is_identical(tables):
    blob = to_bytes(tables)
    doc = json.loads(json.dumps(tables_to_json(from_bytes(blob))))
    again = tables_from_json(doc)
    _same(again, tables)
    assert to_bytes(again) == blob


@pytest.mark.parametrize("where", ["magic", "header", "runs", "tables", "crc"])
def test_a_flipped_byte_anywhere_is_refused(tables, where):
    blob = bytearray(to_bytes(tables))
    offset = {"magic": 2, "header": 20, "runs": HEADER_SIZE + 5, "tables": len(blob) // 2, "crc": len(blob) - 2}[where]
    blob[offset] ^= 0x10
    with pytest.raises(TableFormatError, match="CRC-32 mismatch|bad magic"):
        from_bytes(bytes(blob))


def _resealed(blob: bytearray) -> bytes:
    return bytes(blob[:-4]) + struct.pack("<I", zlib.crc32(bytes(blob[:-4])))


def test_truncated_wrong_version_and_bad_program_are_refused(tables, tmp_path):
    blob = to_bytes(tables)
    with pytest.raises(TableFormatError, match="too short"):
        from_bytes(blob[:20])
    with pytest.raises(TableFormatError, match="announces"):
        from_bytes(blob[:-10])
    wrong = bytearray(blob)
    wrong[8] = 9
    with pytest.raises(TableFormatError, match="format version 9"):
        from_bytes(_resealed(wrong))
    bad_run = bytearray(blob)
    struct.pack_into("<I", bad_run, HEADER_SIZE + 4, tables.n_samples)  # run 0 starts past the tables
    with pytest.raises(TableFormatError, match="run 0 points outside"):
        from_bytes(_resealed(bad_run))
    with pytest.raises(TableFormatError, match="cannot read"):
        read_bin(tmp_path / "missing.bin")


def test_malformed_json_tables_are_refused(tables):
    doc = tables_to_json(tables)
    doc["data"]["knee"]["q"][0] = 40000
    with pytest.raises(TableFormatError, match="int16"):
        tables_from_json(doc)
    with pytest.raises(TableFormatError, match="not a table document"):
        tables_from_json({"joints": ["knee"]})
