"""Packaging: the experiment modules (folder diagrams/) install as ``dnnism_drake.diagrams``,
never as a top-level ``diagrams`` (PyPI has an unrelated package of that name)."""

import os
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _setuptools_config() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]


def _source_dir(package: str, package_dir: dict) -> Path:
    """Where setuptools takes ``package`` from (longest package-dir prefix wins)."""
    parts = package.split(".")
    for i in range(len(parts), 0, -1):
        prefix = ".".join(parts[:i])
        if prefix in package_dir:
            return REPO / package_dir[prefix] / Path(*parts[i:])
    return REPO / Path(*parts)


def test_the_package_list_names_every_package_and_no_top_level_diagrams():
    cfg = _setuptools_config()
    packages, package_dir = cfg["packages"], cfg.get("package-dir", {})
    assert "diagrams" not in packages and all(p.split(".")[0] == "dnnism_drake" for p in packages)
    assert package_dir.get("dnnism_drake.diagrams") == "diagrams"
    for p in packages:
        assert (_source_dir(p, package_dir) / "__init__.py").is_file(), p
    in_tree = {".".join(d.relative_to(REPO).parts) for d in (REPO / "dnnism_drake").rglob("*")
               if d.is_dir() and (d / "__init__.py").is_file()} | {"dnnism_drake"}
    assert in_tree | {"dnnism_drake.diagrams"} == set(packages), "add new subpackages to pyproject.toml"


def test_installed_package_resolves_from_another_directory(tmp_path):
    """The (editable) install maps ``dnnism_drake.diagrams`` to this checkout's diagrams/ and
    installs no top-level ``diagrams``; the registry imports through the new name."""
    code = ("import importlib.util, dnnism_drake.diagrams as d, dnnism_drake.experiments as e; "
            "print(d.__file__); print(importlib.util.find_spec('diagrams')); "
            "print(type(e.find_experiment('duffing-smc').config_type()).__module__)")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    init, spec, module = out.stdout.split("\n")[:3]
    assert Path(init) == REPO / "diagrams" / "__init__.py"
    assert spec == "None" or str(REPO) not in spec, spec
    assert module == "dnnism_drake.diagrams.duffing_smc"
