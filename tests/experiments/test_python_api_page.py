"""docs/python-api.md runs as written: its python cells, in order, in one namespace, in a
fresh folder (as a notebook would run them); about 4 s on one core."""

import os
import re
from pathlib import Path

PAGE = Path(__file__).parents[2] / "docs" / "python-api.md"


def _cells() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", PAGE.read_text(), flags=re.S | re.M)


def _run(cells: list[str], folder: Path) -> dict:
    namespace: dict = {}
    here = os.getcwd()
    os.chdir(folder)
    try:
        for k, cell in enumerate(cells):
            exec(compile(cell, f"{PAGE.name} cell {k + 1}", "exec"), namespace)
    finally:
        os.chdir(here)
    return namespace


def test_the_page_shows_each_workflow_once():
    cells = _cells()
    called = [
        w
        for w in ("reproduce(", "tune(", "sensitivity(", "compare_levels(")
        if any(w in c for c in cells)
    ]
    assert len(cells) == 4 and len(called) == 4


def test_every_cell_runs(tmp_path, capsys):
    ns = _run(_cells(), tmp_path)
    assert (tmp_path / "runs/api/straight/report.md").is_file()
    assert (tmp_path / "runs/api/tune/best_params.toml").is_file()
    assert (tmp_path / "runs/api/sensitivity/tornado.png").is_file()
    assert set(ns["levels"]["levels"]) == {"planar", "contact"}
    assert "2 trials run, 0 successful" in capsys.readouterr().out
