"""notebooks/analysis.ipynb executes on a small benchmarks/paper/results_table.py run."""

from __future__ import annotations

import json

import pytest

from tests.conftest import REPO

nbformat = pytest.importorskip("nbformat", reason="notebook deps: pip install -e '.[dev]'")
nbclient = pytest.importorskip("nbclient", reason="notebook deps: pip install -e '.[dev]'")


def test_results_table_and_notebook(tmp_path, monkeypatch):
    from benchmarks.paper import results_table as rt  # sets MuJoCo's env defaults on import

    out = tmp_path / "results"
    assert rt.main(["--objects", "plate", "--methods", "zigzag", "random", "sac",
                    "--contact", "footprint", "--set", "env.max_steps=60", "--out", str(out),
                    "--no-progress", "--cell-figures"]) == 0
    res = json.loads((out / "results.json").read_text())
    cells = {c["policy"]: c for c in res["cells"]}
    assert cells["zigzag"]["coverage"] >= 0.99 and cells["random"]["n_steps"] == 60
    assert "no shipped agent 'plate'" in cells["sac"]["error"]
    for name in ("table1.md", "table1.csv", "table2.md", "table2.csv", "extra.md",
                 "figures/plate.png", "cells/plate/zigzag/path.csv",
                 "cells/plate/zigzag/coverage.png"):
        assert (out / name).is_file(), name
    table1 = (out / "table1.md").read_text()
    assert "no shipped agent" in table1 and "| plate |" in table1

    monkeypatch.setenv("CPP_RL_RESULTS", str(out))
    nb = nbformat.read(REPO / "notebooks" / "analysis.ipynb", as_version=4)
    client = nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                                     resources={"metadata": {"path": str(REPO / "notebooks")}})
    client.execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.get("outputs", []))
    assert "footprint backend, 1 object(s)" in text
    images = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code"
                 for o in c.get("outputs", []))
    assert images >= 3  # the bar charts, the coverage curves, the path figure
