"""The main job: python -m cpp_rl.plan writes its four outputs; bad input is one line, exit 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from cpp_rl.export import CSV_COLUMNS, read_path_csv
from tests.conftest import REPO


def _run(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "cpp_rl.plan", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=240)


def test_plan_writes_metrics_path_and_figures(tmp_path):
    out = tmp_path / "plan"
    r = _run("object=plate", "policy=zigzag", "contact=footprint", f"out={out}")
    assert r.returncode == 0, r.stderr
    for name in ("metrics.json", "path.csv", "path.png", "coverage.png", "episode.npz"):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    for key in ("path_length_m", "coverage", "s_dgamma_rad", "n_steps", "length_to_90_m",
                "length_to_95_m", "coverage_efficiency"):
        assert key in m
    assert m["coverage"] >= 0.99 and m["policy"] == "zigzag" and not m["sim_failure"]
    assert m["config"]["object"]["name"] == "plate"
    path = read_path_csv(out / "path.csv")
    assert tuple(path) == CSV_COLUMNS and len(path["x"]) == m["n_steps"] + 1
    assert (out / "path.png").stat().st_size > 10_000


@pytest.mark.parametrize("args, needle", [
    (("policy=nope",), "unknown policy 'nope'"),
    (("object=plate", "policy=spiral", "uv=square", "contact=footprint"), "use uv=disk"),
    (("policy.overlap=1.5",), "policy.overlap"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, needle):
    out = tmp_path / "never"
    r = _run(*args, f"out={out}")
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not out.exists()
