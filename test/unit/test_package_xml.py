"""package.xml declares every ROS package and rosdep-keyed Python module that the nodes, the
launch file and the library import (test/unit: reads the sources, imports nothing)."""
import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ROSDEP_KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
               "matplotlib": "python3-matplotlib", "tqdm": "python3-tqdm",
               "numba": "python3-numba", "pandas": "python3-pandas"}
PIP_ONLY = {"rosbags", "pymavlink", "dask"}  # no rosdep key: setup.py's install_requires


def _imported_top_level(paths) -> set[str]:
    names = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {"shepf_ros", "__future__"}


def test_every_import_is_a_dependency():
    depends = {e.text for e in ET.parse(ROOT / "package.xml").getroot() if e.tag == "exec_depend"}
    sources = [*(ROOT / "shepf_ros").rglob("*.py"), *(ROOT / "launch").glob("*.py")]
    imported = _imported_top_level(sources)
    assert {"rclpy", "rcl_interfaces", "std_srvs", "launch_ros"} <= imported  # the scanner sees them
    missing = {name for name in imported - PIP_ONLY if ROSDEP_KEYS.get(name, name) not in depends}
    assert not missing, f"imported but not an exec_depend of package.xml: {sorted(missing)}"
    for name in PIP_ONLY & imported:
        assert name in (ROOT / "setup.py").read_text()
