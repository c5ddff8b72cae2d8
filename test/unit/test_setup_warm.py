"""scripts/warm.py: the bytecode of the imported installed modules, written once."""
import importlib.util
import os
import sys
from importlib.util import cache_from_source
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "warm.py"
_spec = importlib.util.spec_from_file_location("warm", SCRIPT)
warm = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(warm)


def _imported(tmp_path, monkeypatch, name, body):
    """A module ``name`` in ``tmp_path``, imported without writing its bytecode."""
    (tmp_path / f"{name}.py").write_text(body)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    module = importlib.import_module(name)
    monkeypatch.setitem(sys.modules, name, module)
    return module


def test_an_imported_module_without_bytecode_gets_it_once_and_others_are_left(tmp_path, monkeypatch):
    (tmp_path / "site").mkdir()
    inside = _imported(tmp_path / "site", monkeypatch, "warm_inside", "X = 41 + 1\n")
    outside = _imported(tmp_path, monkeypatch, "warm_outside", "Y = 2\n")
    roots = {str(tmp_path / "site")}
    assert warm.installed_sources(roots) == [inside.__file__]  # not the module outside the roots
    assert not os.path.exists(cache_from_source(inside.__file__))
    assert warm.write_bytecode([inside.__file__]) == 0
    pyc = cache_from_source(inside.__file__)
    loaded = importlib.util.spec_from_file_location("warm_check", pyc)  # the bytecode runs
    module = importlib.util.module_from_spec(loaded)
    loaded.loader.exec_module(module)
    assert module.X == 42
    assert warm.installed_sources(roots) == []  # current now
    assert not os.path.exists(cache_from_source(outside.__file__))


def test_a_source_newer_than_its_bytecode_is_compiled_again(tmp_path, monkeypatch):
    (tmp_path / "site").mkdir()
    module = _imported(tmp_path / "site", monkeypatch, "warm_stale", "Z = 1\n")
    roots = {str(tmp_path / "site")}
    warm.write_bytecode(warm.installed_sources(roots))
    pyc = cache_from_source(module.__file__)
    os.utime(pyc, (1.0, 1.0))  # older than its source
    assert warm.installed_sources(roots) == [module.__file__]
