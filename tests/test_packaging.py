"""An installed (not editable) kilotwin has every module and data file: every folder
with an ``__init__.py`` is a listed package, and every data file it reads at run time
(C sources and headers, XML, JSON, TOML) is named by the package-data. An editable
install finds both without the lists, so nothing else would notice: twin.view and
experiments.sensitivity were once left out of the wheel, and channel.h."""

from __future__ import annotations

import fnmatch
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA_SUFFIXES = {".c", ".h", ".xml", ".json", ".toml"}


def _package_dirs(setuptools: dict) -> dict[str, Path]:
    """Each listed package and its folder (from package-dir, dotted names below it)."""
    roots = setuptools["package-dir"]
    out = {}
    for package in setuptools["packages"]:
        base = max((p for p in roots if package == p or package.startswith(p + ".")), key=len)
        rest = package[len(base) :].lstrip(".")
        out[package] = ROOT / roots[base] / Path(*rest.split(".")) if rest else ROOT / roots[base]
    return out


def test_every_data_file_is_in_the_package_data():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = _package_dirs(setuptools)
    globs = setuptools["package-data"]
    missing = []
    for package, folder in dirs.items():
        for path in folder.rglob("*"):
            if path.suffix not in DATA_SUFFIXES or "__pycache__" in path.parts:
                continue
            owner = max(  # the deepest package whose folder holds the file
                (p for p, d in dirs.items() if d in path.parents), key=lambda p: len(dirs[p].parts)
            )
            if owner != package:
                continue
            rel = path.relative_to(folder).as_posix()
            if not any(fnmatch.fnmatch(rel, g) for g in globs.get(package, [])):
                missing.append(f"{package}: {rel}")
    assert not missing, f"not in [tool.setuptools.package-data]: {missing}"
    assert "kilotwin.twin" in globs and any(g.endswith(".h") for g in globs["kilotwin.twin"])


def test_every_package_folder_is_listed():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    roots = setuptools["package-dir"]
    listed = set(setuptools["packages"])
    found = set()
    for base, folder in roots.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join([base, *rel]))
    assert found - listed == set(), "packages missing from pyproject"
    assert listed - found == set(), "listed packages without a folder"
