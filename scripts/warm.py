"""Fill the two caches a new venv lacks, once, at set-up instead of in every process.

    python scripts/warm.py kernels          # compile the numba kernels into their cache (~16 s)
    python scripts/warm.py modules [--test] # import every shepf_ros module (and, with --test, the
                                            # test modules' imports) and write the .pyc of each
                                            # installed module that was imported

``scripts/setup.sh`` runs the two side by side. The kernels: each process that imports them
before the cache exists compiles them again (both pytest-xdist workers of a first test run).
The bytecode: where ``PYTHONDONTWRITEBYTECODE`` is set, a module without a ``.pyc`` is compiled
from source by every process that imports it; the packages are installed without their
bytecode (compiling all of site-packages takes ~17 s here), and only what shepf_ros and its
tests import gets it here. The package's own sources are left as they are (the setting holds
for them).
"""
from __future__ import annotations

import argparse
import os
import pkgutil
import py_compile
import sys
import sysconfig
from importlib.util import cache_from_source
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMPILED = "shepf_ros.core.kernels."  # their modules compile at import: the kernels' process


def import_package() -> list[str]:
    """Import every module of shepf_ros but the compiled kernels; the names of those that fail
    (with their error)."""
    import shepf_ros

    failed = []
    for info in pkgutil.walk_packages(shepf_ros.__path__, "shepf_ros."):
        if info.name.startswith(COMPILED) or info.name.endswith(".__main__"):  # __main__ runs a CLI
            continue
        try:
            __import__(info.name)
        except Exception as exc:  # noqa: BLE001 - reported, the set-up goes on
            failed.append(f"{info.name}: {exc}")
    return failed


def collect_tests() -> None:
    """Import the test modules (pytest's collection, nothing run)."""
    import pytest

    pytest.main(["--collect-only", "-q", "-p", "no:cacheprovider", str(ROOT / "test")])


def installed_sources(roots: set[str] | None = None) -> list[str]:
    """Source files of the imported modules under ``roots`` (default: site-packages) that have
    no current .pyc."""
    if roots is None:
        roots = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    out = []
    for module in list(sys.modules.values()):
        path = getattr(module, "__file__", None) or ""
        if not path.endswith(".py") or not any(path.startswith(r + os.sep) for r in roots):
            continue
        pyc = cache_from_source(path)
        if not os.path.exists(pyc) or os.path.getmtime(pyc) < os.path.getmtime(path):
            out.append(path)
    return out


def write_bytecode(paths: list[str]) -> int:
    """Compile ``paths`` to their .pyc (as pip's install would); the number that failed."""
    failed = 0
    for path in paths:
        try:
            py_compile.compile(path, doraise=True, invalidation_mode=py_compile.PycInvalidationMode.TIMESTAMP)
        except (py_compile.PyCompileError, OSError):
            failed += 1
    return failed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("kernels", "modules"))
    ap.add_argument("--test", action="store_true", help="also the imports of the test modules")
    args = ap.parse_args(argv)
    if args.what == "kernels":
        from shepf_ros.core import kernels

        if not kernels.enabled():
            print("warm: no kernels to compile (numba missing, or SHEPF_KERNELS=numpy)", file=sys.stderr)
    else:
        os.environ["SHEPF_KERNELS"] = "numpy"  # the kernels are the other process's
        for line in import_package():
            print(f"warm: cannot import {line}", file=sys.stderr)
        if args.test:
            collect_tests()
    failed = write_bytecode(installed_sources())
    if failed:
        print(f"warm: {failed} installed modules could not be compiled (they compile at each import)",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
