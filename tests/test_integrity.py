"""``elltio verify DIR``: a table directory passes only when every file agrees with every other
and with the recorded hashes; each disagreement is a FAIL (exit 1) with its reason."""

import hashlib
import json
import re
import shutil

import pytest
from typer.testing import CliRunner

from elltio.export.errors import IntegrityError
from elltio.export.exporter import check_table_dir, document_digest
from elltio.fitting.model import PAPER_EXERCISES
from elltio.pipeline.cli import app

runner = CliRunner()


def _joint(p):
    return {"B": p.B, "C": p.C, "Ci": p.Ci, "omega": p.omega, "t_shift": 0.0, "sat_low": p.sat_low,
            "sat_high": p.sat_high, "form": "intended"}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """One export of the paper's exercise 2 (1 repetition), shared by the tampering cases."""
    base = tmp_path_factory.mktemp("integrity")
    ex = PAPER_EXERCISES["exercise2"]
    fit = base / "fit.json"
    fit.write_text(json.dumps({"sessions": [{"session_id": "S01", "source": "none",
                                             "joints": {j: _joint(ex[j]) for j in ("knee", "ankle")}}]}))
    result = runner.invoke(app, ["export", str(fit), "--out", str(base / "tables"), "--repetitions", "1"])
    assert result.exit_code == 0, result.output
    return base / "tables"


def _copy(exported, tmp_path):
    out = tmp_path / "tables"
    shutil.copytree(exported, out)
    return out


def _edit_json(folder, change, rehash=False):
    path = folder / "trajectory.json"
    doc = json.loads(path.read_text())
    change(doc)
    if rehash:  # a careful hand (or a broken tool) that recomputes every hash
        for name, entry in doc["files"].items():
            entry["sha256"] = hashlib.sha256((folder / name).read_bytes()).hexdigest()
        doc["document_sha256"] = document_digest(doc)
    path.write_text(json.dumps(doc, indent=1))


def _fails(folder, *expected):
    result = runner.invoke(app, ["verify", str(folder)])
    assert result.exit_code == 1, result.output
    assert "FAIL" in result.output
    for text in expected:
        assert text in result.output, result.output
    return result.output


def test_the_untouched_directory_agrees(exported):
    doc = check_table_dir(exported)
    assert doc["document_sha256"] == document_digest(doc)
    assert set(doc["files"]) == {"trajectory.h", "trajectory.c", "trajectory_bin.h", "trajectory_bin.c",
                                 "trajectory.bin"}


def test_a_changed_digit_in_the_json_tables(exported, tmp_path):
    out = _copy(exported, tmp_path)

    def bump(doc):
        doc["tables"]["data"]["knee"]["q"][50] += 1

    _edit_json(out, bump)
    _fails(out, "edited after the export", "tables.data.knee.q differs from trajectory.bin at sample 50")
    _edit_json(out, lambda doc: None, rehash=True)  # the document hash recomputed: the .bin still disagrees
    _fails(out, "tables.data.knee.q differs from trajectory.bin at sample 50")


def test_limits_edited_from_60_to_90_degrees(exported, tmp_path):
    out = _copy(exported, tmp_path)

    def widen(doc):
        assert doc["limits_applied"]["comfort"]["knee"]["max_deg"] == 60.0
        doc["limits_applied"]["comfort"]["knee"]["max_deg"] = 90.0

    _edit_json(out, widen)
    _fails(out, "trajectory.json: its content differs from the exported document")


def test_entries_removed_from_the_file_list(exported, tmp_path):
    out = _copy(exported, tmp_path)
    _edit_json(out, lambda doc: doc["files"].pop("trajectory.c"))
    _fails(out, "field 'files' lists", "missing ['trajectory.c']")
    out2 = _copy(exported, tmp_path / "b")
    _edit_json(out2, lambda doc: doc.pop("files"), rehash=False)
    _fails(out2, "field 'files' lists []")


def test_c_tables_that_differ_from_the_bin(exported, tmp_path):
    out = _copy(exported, tmp_path)
    source = out / "trajectory.c"
    text = source.read_text()
    head, sep, rest = text.partition("elltio_traj_knee")
    match = re.search(r"\{\s*(-?\d+),", rest)  # the first table value: one unit off
    rest = rest[:match.start(1)] + str(int(match.group(1)) + 1) + rest[match.end(1):]
    source.write_text(head + sep + rest)
    _edit_json(out, lambda doc: None, rehash=True)  # the hashes agree: only the comparison with the .bin sees it
    _fails(out, "trajectory.c: differs from the C that trajectory.bin's tables give")
    out2 = _copy(exported, tmp_path / "h")
    header = out2 / "trajectory.h"
    assert "ELLTIO_TRAJ_TABLE_RATE_HZ 100" in header.read_text()
    header.write_text(header.read_text().replace("ELLTIO_TRAJ_TABLE_RATE_HZ 100", "ELLTIO_TRAJ_TABLE_RATE_HZ 50"))
    _edit_json(out2, lambda doc: None, rehash=True)
    _fails(out2, "trajectory.h: differs from the C that trajectory.bin's tables give")


def test_a_damaged_bin_and_a_missing_file(exported, tmp_path):
    out = _copy(exported, tmp_path)
    blob = bytearray((out / "trajectory.bin").read_bytes())
    blob[100] ^= 0x01
    (out / "trajectory.bin").write_bytes(bytes(blob))
    _fails(out, "trajectory.bin: differs from the exported file", "CRC-32 mismatch")
    (out / "trajectory.h").unlink()
    with pytest.raises(IntegrityError) as info:
        check_table_dir(out)
    assert any("trajectory.h: missing" in r for r in info.value.reasons)


def test_json_output_and_not_an_export_directory(exported, tmp_path):
    out = _copy(exported, tmp_path)
    _edit_json(out, lambda doc: doc.update(software_version="9.9"))
    result = runner.invoke(app, ["verify", str(out), "--json"])
    assert result.exit_code == 1
    doc = json.loads(result.stdout)
    assert doc["pass"] is False and any("edited after the export" in r for r in doc["reasons"])
    (tmp_path / "empty").mkdir()
    result = runner.invoke(app, ["verify", str(tmp_path / "empty")])
    assert result.exit_code == 2 and "an elltio export directory" in result.output
