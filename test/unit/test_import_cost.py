"""What an import may cost: no model loaded and no filter stepped on import (issue 19).

The MAVLink mapper (the bridge node, the ``.tlog`` reader) and the parameter schema need none of
the filters; ``core.estimators.warm_up`` runs where a start is (the estimator node's constructor,
the replay's start, ``make_estimator``), never on import. Each check runs in a fresh interpreter
so that what this test process already imported does not hide an import.
"""
import subprocess
import sys

import pytest


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint('\\n'.join(sys.modules))"],
                         check=True, capture_output=True, text=True, timeout=120).stdout
    return set(out.split())


@pytest.mark.parametrize("module", ["shepf_ros.io.mavlink.mapper", "shepf_ros.estimation.params"])
def test_import_loads_no_filter(module):
    loaded = _modules_after(f"import {module}")
    assert module in loaded
    for heavy in ("shepf_ros.core.estimators", "shepf_ros.core.kernels", "numba", "shepf_ros.core.rbpf"):
        assert heavy not in loaded, f"importing {module} imports {heavy}"


def test_import_of_estimators_does_not_warm_up():
    code = ("import shepf_ros.core.estimators as e\n"
            "assert not e._warm, 'warm_up ran on import'\n"
            "assert e.warm_up() > 0 and e._warm and e.warm_up() == 0.0\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)

