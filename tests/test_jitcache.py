"""numba's cache folder follows the kernels' sources (elltio.jitcache)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from elltio import jitcache

ROOT = Path(__file__).resolve().parent.parent


def _tree(tmp_path: Path) -> Path:
    for rel, text in {"fitting/k.py": "@njit(cache=True)\ndef f(x):\n    return x\n",
                      "fitting/caller.py": "@njit(cache=True)\ndef g(x):\n    return f(x)\n",
                      "fitting/plain.py": "def h():\n    return 1\n", "export/e.py": "X = 1\n"}.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    return tmp_path


def test_the_folder_changes_with_any_kernel_module_only(tmp_path):
    """A callee's change gives its callers a new cache too; a module without kernels does not."""
    root = _tree(tmp_path)
    assert [p.name for p in jitcache.kernel_sources(root)] == ["caller.py", "k.py"]
    first = jitcache.sources_digest(root)
    (root / "fitting" / "plain.py").write_text("def h():\n    return 2\n")
    assert jitcache.sources_digest(root) == first
    (root / "fitting" / "k.py").write_text("@njit(cache=True)\ndef f(x):\n    return x + 1\n")
    assert jitcache.sources_digest(root) != first


def test_configure_sets_the_folder_unless_the_user_did(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    folder = jitcache.configure(_tree(tmp_path / "src"))
    assert folder is not None and Path(folder).is_dir() and os.environ["NUMBA_CACHE_DIR"] == folder
    assert Path(folder).parent == tmp_path / "cache" / "elltio"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert jitcache.configure(_tree(tmp_path / "src")) is None
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine")


def test_numba_uses_it_in_a_fresh_process(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    out = subprocess.run([sys.executable, "-c", "import elltio.fitting.kernels, numba.core.config as c; "
                          "print(c.CACHE_DIR)"], capture_output=True, text=True, env=env, cwd=tmp_path, check=True)
    assert out.stdout.strip() == str(tmp_path / "elltio" / f"numba-{jitcache.sources_digest(ROOT)}")
