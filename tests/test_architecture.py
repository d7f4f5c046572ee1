"""The project's structural rules: one namespace, one-way imports, error families, packaging."""

import ast
import importlib
import inspect
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ORDER = ["pipeline", "export", "fitting", "capture"]  # each may import those to its right
# Inside export: the gate and the exporter may import every room; each room only the rooms to
# its right, and the two leaves of the top level (errors, envelope), which import no room.
EXPORT_ORDER = ["control", "firmware", "routine", "plant"]
SOURCE_DIRS = ORDER + ["benchmarks", "data", "tests", "elltio"]


def _imports(path: Path) -> list[tuple[str, bool]]:
    """Every absolute module imported by a file, and whether the import sits inside a function."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    inner: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            inner.update(id(n) for n in ast.walk(node) if n is not node)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, id(node) in inner) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out += [(node.module, id(node) in inner)]
            out += [(f"{node.module}.{alias.name}", id(node) in inner) for alias in node.names]
    return out


def _py_files(folder: str):
    return sorted((ROOT / folder).rglob("*.py"))


@pytest.mark.parametrize("package", ORDER)
def test_imports_go_one_way(package):
    forbidden = {f"elltio.{p}" for p in ORDER[: ORDER.index(package)]}
    offenders = {
        str(path.relative_to(ROOT)): sorted({m for m, _ in _imports(path) if m.split(".")[:2] and
                                             ".".join(m.split(".")[:2]) in forbidden})
        for path in _py_files(package)
    }
    assert {k: v for k, v in offenders.items() if v} == {}, f"{package} imports packages to its left"


@pytest.mark.parametrize("room", EXPORT_ORDER)
def test_export_rooms_import_one_way_and_never_the_top(room):
    forbidden = {f"elltio.export.{r}" for r in EXPORT_ORDER[: EXPORT_ORDER.index(room)]}
    forbidden |= {"elltio.export.gate", "elltio.export.exporter"}
    offenders = {}
    for path in _py_files(f"export/{room}"):
        bad = sorted({m for m, _ in _imports(path) if ".".join(m.split(".")[:3]) in forbidden})
        if bad:
            offenders[str(path.relative_to(ROOT))] = bad
    assert offenders == {}


@pytest.mark.parametrize("leaf", ["errors", "envelope"])
def test_export_leaves_import_no_room(leaf):
    assert [m for m, _ in _imports(ROOT / "export" / f"{leaf}.py") if m.startswith("elltio.export.")
            and m.split(".")[2] in EXPORT_ORDER + ["gate", "exporter"]] == []


def test_export_has_its_four_rooms_and_a_small_top():
    rooms = sorted(p.name for p in (ROOT / "export").iterdir() if p.is_dir() and p.name != "__pycache__")
    assert rooms == sorted(EXPORT_ORDER)
    top = sorted(p.stem for p in (ROOT / "export").glob("*.py"))
    assert top == ["__init__", "envelope", "errors", "exporter", "gate"]
    public = importlib.import_module("elltio.export")
    assert public.__all__ and all(hasattr(public, name) for name in public.__all__)


def test_export_has_no_function_level_import_of_its_own_modules():
    """Inside export nothing dodges a cycle with a lazy import: the rooms' order is real."""
    offenders = {}
    for path in _py_files("export"):
        own = sorted({m for m, inner in _imports(path) if inner and m.startswith("elltio.export.")})
        if own:
            offenders[str(path.relative_to(ROOT))] = own
    assert offenders == {}


@pytest.mark.parametrize("folder", SOURCE_DIRS)
def test_every_import_goes_through_the_elltio_namespace(folder):
    bare = {m for path in _py_files(folder) for m, _ in _imports(path) if m.split(".")[0] in ORDER}
    assert bare == set(), f"{folder} imports generic top-level names"


@pytest.mark.parametrize("package", ORDER)
def test_package_errors_subclass_builtins(package):
    module = importlib.import_module(f"elltio.{package}.errors")
    classes = [c for _, c in inspect.getmembers(module, inspect.isclass) if c.__module__ == module.__name__]
    assert classes
    for cls in classes:
        assert issubclass(cls, (ValueError, OSError)) or cls.__name__ in {"CaptureError"}, cls


def test_capture_errors_map_to_value_or_os_error():
    from elltio.capture import errors

    assert issubclass(errors.LinkError, OSError)
    for name in ("ProtocolError", "SessionError", "CalibrationError", "ConfigError"):
        assert issubclass(getattr(errors, name), ValueError)


def test_pyproject_installs_one_namespace_and_no_shadowing_distribution():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    setup = project["tool"]["setuptools"]
    assert all(p == "elltio" or p.startswith("elltio.") for p in setup["packages"])
    assert setup["package-dir"] == {f"elltio.{p}": p for p in ["capture", "fitting", "export", "pipeline"]}
    deps = project["project"]["dependencies"] + sum(project["project"]["optional-dependencies"].values(), [])
    names = {d.split(">")[0].split("=")[0].split("[")[0].strip().lower() for d in deps}
    assert not names & set(ORDER)
    assert project["project"]["scripts"]["elltio"] == "elltio.pipeline.cli:main"


def _run_elsewhere(tmp_path, *args):
    """Run the installed interpreter outside the checkout, so the working directory is not on sys.path."""
    return subprocess.run([sys.executable, *args], cwd=tmp_path, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("name", ORDER)
def test_generic_top_level_names_are_not_installed(tmp_path, name):
    proc = _run_elsewhere(tmp_path, "-c", f"import {name}")
    assert proc.returncode != 0 and "ModuleNotFoundError" in proc.stderr


def test_python_dash_m_elltio_and_the_script_are_the_same_command(tmp_path):
    proc = _run_elsewhere(tmp_path, "-m", "elltio", "--help")
    assert proc.returncode == 0 and "capture" in proc.stdout and "export" in proc.stdout
    script = Path(sys.executable).with_name("elltio")
    proc2 = subprocess.run([str(script), "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc2.returncode == 0 and proc2.stdout == proc.stdout


def test_tests_folder_is_flat():
    assert not (ROOT / "tests" / "__init__.py").exists()
    assert not [p for p in (ROOT / "tests").iterdir() if p.is_dir() and p.name != "__pycache__"]


def test_ci_runs_the_readme_test_command():
    ci = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if "pytest" in line]
    assert ci and ci[0].strip() in (ROOT / "README.md").read_text()
