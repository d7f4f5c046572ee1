"""Batches: directories, globs, parallel processes, one broken session among good ones."""

import io

import pytest

from elltio.capture.demonstration import generate
from elltio.capture.session import Recording, write_session
from elltio.fitting.batch import Progress, expand_paths, fit_many


def make_session(folder, seed, duration=40.0):
    t, angles = generate("exercise2", duration_s=duration, seed=seed)
    write_session(folder, Recording(str(folder), t, angles),
                  {"session_id": folder.name, "patient_id": "P0007", "exercise": "exercise2", "synthetic": True})
    return folder


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """clinic/{a,b,c}/ sessions, clinic/loose.csv, clinic/broken/ (a truncated samples file)."""
    root = tmp_path_factory.mktemp("clinic")
    for i, name in enumerate("abc"):
        make_session(root / name, seed=40 + i)
    t, angles = generate("exercise2", duration_s=40.0, seed=44)
    Recording(str(root / "loose.csv"), t, {"knee": angles["knee"]}).to_frame().to_csv(root / "loose.csv", index=False)
    broken = make_session(root / "broken", seed=45)
    text = (broken / "samples.csv").read_text()
    (broken / "samples.csv").write_text(text[: len(text) // 2].rsplit(",", 1)[0])  # cut mid-row
    return root


def test_expand_directories_and_globs(tree):
    found, failures = expand_paths([tree])
    names = sorted(p.split("/")[-1] for p in found)
    assert names == ["a", "b", "broken", "c", "loose.csv"]  # samples.csv of a session is not a session
    assert failures == []
    found, _ = expand_paths([str(tree / "?"), str(tree / "a")])
    assert [p.split("/")[-1] for p in found] == ["a", "b", "c"]  # sorted, no duplicates
    found, failures = expand_paths([str(tree / "nothing*")])
    assert found == [] and "matches no file" in failures[0].error


def test_one_broken_session_does_not_stop_the_batch(tree, capsys):
    res = fit_many([tree], workers=2, progress=False)
    assert len(res.sessions) == 4
    assert [f.source.split("/")[-1] for f in res.failures] == ["broken"]
    err = res.failures[0].error
    assert "broken/samples.csv" in err and "row" in err and "expected a finite number" in err
    assert not res.ok
    doc = res.to_dict()
    assert set(doc) == {"sessions", "failures"} and doc["failures"][0]["source"].endswith("broken")
    assert {s["session_id"] for s in res.sessions if s["session_id"]} == {"a", "b", "c"}
    assert capsys.readouterr().err == ""  # quiet when not asked (and not a terminal)


def test_in_process_and_parallel_give_the_same_result(tree):
    assert fit_many(str(tree / "a"), workers=1).sessions[0]["session_id"] == "a"  # a lone path
    one = fit_many([tree / "a", tree / "b"], workers=1)
    two = fit_many([tree / "a", tree / "b"], workers=2)
    assert one.sessions == two.sessions
    assert [s["session_id"] for s in one.sessions] == ["a", "b"]  # input order kept


def test_progress_bar_when_asked(tree, capsys):
    fit_many([tree / "a"], workers=1, progress=True)
    err = capsys.readouterr().err
    assert err.startswith("\rfit [") and "1/1" in err and err.endswith("\n")


def test_progress_bar_text():
    out = io.StringIO()
    bar = Progress(4, stream=out)
    bar.update(1)
    bar.update(3, failed=1)
    text = out.getvalue()
    assert text.startswith("\rfit [") and "1/4" in text and "4/4" in text and "1 failed" in text
    assert text.endswith("\n")
    silent = io.StringIO()
    Progress(4, stream=silent, enabled=False).update(4)
    assert silent.getvalue() == ""


def test_blas_threads_are_limited_and_restored():
    import numpy  # noqa: F401  (the libraries are loaded)

    from elltio.fitting.batch import _blas_libraries, limit_blas_threads, restore_blas_threads

    libs = _blas_libraries()
    before = limit_blas_threads(1)
    try:
        assert len(before) == len(libs)
        assert all(getter() == 1 for _, getter in libs)
    finally:
        restore_blas_threads(before)
    assert [getter() for _, getter in libs] == before
