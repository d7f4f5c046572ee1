"""The project's structural rules: one-way imports, error families, packaging."""

import ast
import importlib
import inspect
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ORDER = ["pipeline", "export", "fitting", "capture"]  # each may import those to its right


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", ORDER)
def test_imports_go_one_way(package):
    forbidden = set(ORDER[: ORDER.index(package)])
    offenders = {
        str(path.relative_to(ROOT)): sorted(_imports(path) & forbidden)
        for path in (ROOT / package).rglob("*.py")
        if _imports(path) & forbidden
    }
    assert offenders == {}, f"{package} imports packages to its left: {offenders}"


@pytest.mark.parametrize("package", ORDER)
def test_package_errors_subclass_builtins(package):
    module = importlib.import_module(f"{package}.errors")
    classes = [c for _, c in inspect.getmembers(module, inspect.isclass) if c.__module__ == module.__name__]
    assert classes
    for cls in classes:
        assert issubclass(cls, (ValueError, OSError)) or cls.__name__ in {"CaptureError"}, cls


def test_capture_errors_map_to_value_or_os_error():
    from capture import errors

    assert issubclass(errors.LinkError, OSError)
    for name in ("ProtocolError", "SessionError", "CalibrationError", "ConfigError"):
        assert issubclass(getattr(errors, name), ValueError)


def test_pyproject_lists_the_four_packages_and_no_shadowing_distribution():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert project["tool"]["setuptools"]["packages"] == ["capture", "fitting", "export", "pipeline"]
    deps = project["project"]["dependencies"] + sum(project["project"]["optional-dependencies"].values(), [])
    names = {d.split(">")[0].split("=")[0].split("[")[0].strip().lower() for d in deps}
    assert not names & set(ORDER)
    assert project["project"]["scripts"]["elltio"] == "pipeline.cli:main"


def test_tests_folder_is_flat():
    assert not (ROOT / "tests" / "__init__.py").exists()
    assert not [p for p in (ROOT / "tests").iterdir() if p.is_dir() and p.name != "__pycache__"]


def test_ci_runs_the_readme_test_command():
    ci = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if "pytest" in line]
    assert ci and ci[0].strip() in (ROOT / "README.md").read_text()
