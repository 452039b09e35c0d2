"""The baselines' per-object overlap: the search of benchmarks/paper/tune_baselines.py on a fake
evaluator with a known coverage curve, the resolution of the overlap a plan uses (explicit
policy.overlap, the object's tuned value, the default), bad values, and the conf writer."""

from __future__ import annotations

import json
import logging

import pytest
import yaml

from benchmarks.paper import tune_baselines as tb
from cpp_rl.config import CONF_DIR
from cpp_rl.errors import ConfigError
from cpp_rl.policies import make_policy
from cpp_rl.policies.base import DEFAULT_OVERLAP, PolicyContext, resolve_overlap
from tests.conftest import compose_cfg, geometry


def curve(threshold: float, fail_at=()):
    """A fake trial: coverage rises linearly through 0.95 at ``threshold``; overlaps in
    ``fail_at`` end in a sim failure. Records the overlaps asked for."""
    asked = []

    def trial(overlap: float) -> dict:
        asked.append(overlap)
        return {"coverage": 0.95 + (overlap - threshold), "path_length_m": 1.0 + overlap,
                "sim_failure": any(abs(overlap - f) < 1e-9 for f in fail_at),
                "failure_cause": "tracking"}

    return trial, asked


def test_search_scans_then_bisects_to_the_smallest_overlap():
    trial, asked = curve(0.26)
    found = tb.search_overlap(trial, 0.95)
    # grid 0.0 .. 0.3 (0.3 is the first to reach 0.95), then 0.25 (no), 0.275 (yes): 0.025 apart
    assert asked == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.25, 0.275])
    assert found["overlap"] == pytest.approx(0.275)
    assert found["chosen"]["overlap"] == found["overlap"] and found["chosen"]["reached"]
    assert [t["reached"] for t in found["trials"]] == [False] * 3 + [True, False, True]
    assert found["sim_failures"] == 0


def test_search_bisects_down_to_tol():
    trial, asked = curve(0.33)
    found = tb.search_overlap(trial, 0.95, tol=0.0125)
    # 0.4 first; 0.35 yes, 0.325 no, 0.3375 yes (0.0125 apart)
    assert asked == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.35, 0.325, 0.3375])
    assert found["overlap"] == pytest.approx(0.3375)


def test_search_edges():
    trial, asked = curve(-0.5)  # everything reaches: 0.0, nothing below it to bisect
    assert tb.search_overlap(trial, 0.95)["overlap"] == 0.0 and asked == [0.0]
    trial, asked = curve(5.0)  # nothing reaches: every grid value tried, none chosen
    found = tb.search_overlap(trial, 0.95)
    assert found["overlap"] is None and found["chosen"] is None and asked == tb.GRID
    trial, asked = curve(0.26)  # the grid only (tol None): the first grid value reaching it
    assert tb.search_overlap(trial, 0.95, [0.1, 0.3, 0.5], tol=None)["overlap"] == 0.3
    assert asked == [0.1, 0.3]
    for grid, tol in (([0.2, 0.1], 0.025), ([], 0.025), ([0.1], 0.0)):
        with pytest.raises(ConfigError):
            tb.search_overlap(trial, 0.95, grid, tol)


def test_search_from_a_start_walks_the_grid_to_the_same_answer():
    for start, expected in ((0.5, [0.5, 0.4, 0.3, 0.2, 0.25, 0.275]),
                            (0.12, [0.1, 0.2, 0.3, 0.25, 0.275]),
                            (0.0, [0.0, 0.1, 0.2, 0.3, 0.25, 0.275])):
        trial, asked = curve(0.26)
        found = tb.search_overlap(trial, 0.95, start=start)
        assert asked == pytest.approx(expected) and found["overlap"] == pytest.approx(0.275)
    trial, asked = curve(-0.5)  # every value reaches: down to the grid's first
    assert tb.search_overlap(trial, 0.95, start=0.3)["overlap"] == 0.0
    assert asked == [0.3, 0.2, 0.1, 0.0]
    trial, asked = curve(5.0)  # none does: up to the grid's last
    assert tb.search_overlap(trial, 0.95, start=0.5)["overlap"] is None
    assert asked == [0.5, 0.6, 0.7]


def test_a_sim_failure_does_not_reach_the_target():
    trial, asked = curve(0.26, fail_at=(0.3,))
    found = tb.search_overlap(trial, 0.95)
    # 0.3 fails in the simulation: 0.4 is the first to reach, then 0.35 yes, 0.325 yes
    assert asked == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.35, 0.325])
    assert found["overlap"] == pytest.approx(0.325)
    assert found["sim_failures"] == 1
    assert not found["trials"][3]["reached"] and found["trials"][3]["sim_failure"]


# ------------------------------------------------------------------------------ resolution
def test_overlap_resolution_order(caplog):
    tuned = "++object.baselines={zigzag:{overlap:0.3},spiral:{overlap:0.45}}"
    cfg = compose_cfg("object=plate", "policy=zigzag", "contact=footprint", tuned)
    assert cfg.policy.overlap is None
    value, source = resolve_overlap(cfg)
    assert value == pytest.approx(0.3) and "object.baselines.zigzag.overlap" in source
    explicit = compose_cfg("object=plate", "policy=zigzag", tuned, "policy.overlap=0.2")
    assert resolve_overlap(explicit) == (pytest.approx(0.2), "policy.overlap")
    plain = compose_cfg("object=plate", "policy=zigzag")
    assert resolve_overlap(plain) == (DEFAULT_OVERLAP, "default") and DEFAULT_OVERLAP == 0.1
    spiral = compose_cfg("object=disk_plate", "policy=spiral", tuned)
    assert resolve_overlap(spiral)[0] == pytest.approx(0.45)
    # the plan uses it, and says so
    g = geometry("plate")
    policy = make_policy(cfg)
    assert policy.spacing_m() == pytest.approx(0.105 * 0.7)
    with caplog.at_level(logging.INFO, logger="cpp_rl.policies.zigzag"):
        policy.reset(PolicyContext(g, cfg))
    assert "overlap 0.300 from object.baselines.zigzag.overlap of plate" in caplog.text
    assert make_policy(explicit).spacing_m() == pytest.approx(0.105 * 0.8)
    assert make_policy(plain).spacing_m() == pytest.approx(0.105 * 0.9)


def test_sponge_yaws_resolution_order():
    """SPONGE's yaws a press: policy.sponge_yaws, else the object's tuned value (bowl1 ships
    12), else 6."""
    from cpp_rl.policies.base import resolve_tuned

    bowl1 = compose_cfg("object=bowl1", "policy=sponge")
    assert resolve_tuned(bowl1, "sponge_yaws", 6) == (12, "object.baselines.sponge.sponge_yaws "
                                                          "of bowl1")
    assert resolve_tuned(compose_cfg("object=bowl1", "policy=sponge", "policy.sponge_yaws=4"),
                         "sponge_yaws", 6) == (4, "policy.sponge_yaws")
    assert resolve_tuned(compose_cfg("object=bowl2", "policy=sponge"), "sponge_yaws", 6) == \
        (6, "default")


@pytest.mark.parametrize("override, key", [
    ("+object.baselines.sponge.sponge_yaws=0", "object.baselines.sponge.sponge_yaws"),
    ("+object.baselines.sponge.sponge_yaws=2.5", "object.baselines.sponge.sponge_yaws"),
    ("+object.baselines.zigzag.overlap=1.5", "object.baselines.zigzag.overlap"),
    ("+object.baselines.zigzag.overlap=-0.1", "object.baselines.zigzag.overlap"),
    ("+object.baselines.spiral.overlap=abc", "object.baselines.spiral.overlap"),
    ("+object.baselines.zigzag.spacing=0.1", "object.baselines.zigzag.spacing"),
    ("policy.overlap=1.0", "policy.overlap"),
])
def test_bad_overlaps_name_their_key(override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        compose_cfg("object=plate", "policy=zigzag", override)


def test_every_object_file_composes_with_its_baselines():
    for path in sorted((CONF_DIR / "object").glob("*.yaml")):
        cfg = compose_cfg(f"object={path.stem}", "policy=zigzag")
        for method, keys in cfg.object.baselines.items():
            tuned = {"sponge_yaws"} if method == "sponge" else {"overlap"}
            assert method in [*tb.METHODS, "sponge"] and set(keys) <= tuned, path


# ------------------------------------------------------------------------------ conf writer
CELL = {"contact": "mujoco", "overlap": 0.275,
        "chosen": {"coverage": 0.961, "path_length_m": 1.234, "n_steps": 321}}


def test_write_baselines_appends_and_keeps_the_rest():
    text = "# Object 4\nname: bowl4\nsource: sponge\nup_axis: \"+y\"\n\n"
    out = tb.write_baselines(text, {"zigzag": tb.format_entry("zigzag", CELL)}, "baselines:")
    assert out.startswith("# Object 4\nname: bowl4\nsource: sponge\nup_axis: \"+y\"\nbaselines:")
    data = yaml.safe_load(out)
    assert data["baselines"] == {"zigzag": {"overlap": 0.275}} and data["name"] == "bowl4"
    assert "96.1 %, 1.23 m, 321 steps" in out
    # a second write replaces its entry, keeps the other method's line (and its comment) and
    # every line outside the block
    text2 = out.replace("baselines:", "description: x\nbaselines:") + "roi:\n  mode: view\n"
    text2 = text2.replace("roi:", "  spiral: {overlap: 0.4}  # by hand\nroi:")
    out2 = tb.write_baselines(text2, {"zigzag": "  zigzag: {overlap: 0.3}"}, "baselines:  # new")
    data2 = yaml.safe_load(out2)
    assert data2["baselines"] == {"zigzag": {"overlap": 0.3}, "spiral": {"overlap": 0.4}}
    assert data2["roi"] == {"mode": "view"} and data2["description"] == "x"
    assert "  spiral: {overlap: 0.4}  # by hand" in out2 and "baselines:  # new" in out2
    assert out2.splitlines()[:5] == text2.splitlines()[:5]


def test_a_trial_is_one_whole_episode_of_the_plan():
    cfg = compose_cfg("object=plate", "policy=zigzag", "contact=footprint")
    g = geometry("plate")
    rows = [tb.episode_trial(cfg, g, o) for o in (0.0, 0.5)]
    for row in rows:
        assert set(row) == set(tb.TRIAL_KEYS) and 0.0 < row["coverage"] <= 1.0
        assert row["stop_reason"] == "policy_done" and not row["sim_failure"]
    # denser lanes: 2 lanes at overlap 0 (0.105 m apart on the 0.2 m plate), 4 at 0.5
    assert rows[1]["path_length_m"] > 1.5 * rows[0]["path_length_m"]
    assert rows[1]["n_steps"] > rows[0]["n_steps"]


def test_main_writes_record_and_conf_and_resumes(tmp_path, monkeypatch):
    conf = tmp_path / "plate.yaml"
    original = (CONF_DIR / "object" / "plate.yaml").read_text()
    conf.write_text(original)
    monkeypatch.setattr(tb, "object_yaml", lambda obj: conf)
    fake, asked = curve(0.15)

    def trial(cfg, geometry, overlap, backend=None):
        assert cfg.object.name == "plate" and cfg.contact.backend == "footprint"
        return {k: None for k in tb.TRIAL_KEYS} | fake(overlap) | {"n_steps": 100,
                                                                    "wall_time_s": 0.0}

    monkeypatch.setattr(tb, "episode_trial", trial)
    record = tmp_path / "tune.json"
    argv = ["--objects", "plate", "--methods", "zigzag", "--contact", "footprint",
            "--grid", "0.0", "0.2", "0.4", "--tol", "0.1", "--json", str(record),
            "--write-conf", "--no-progress"]
    assert tb.main(argv) == 0
    assert asked == pytest.approx([0.0, 0.2, 0.1])
    data = json.loads(record.read_text())
    (cell,) = data["cells"]
    assert cell["complete"] and cell["object"] == "plate" and cell["method"] == "zigzag"
    assert cell["overlap"] == pytest.approx(0.2) and cell["chosen"]["reached"]
    assert [t["reached"] for t in cell["trials"]] == [False, True, False]
    assert {"overlap", "coverage", "path_length_m", "n_steps", "sim_failure"} <= set(
        cell["trials"][0])
    written = conf.read_text()
    assert written.startswith(original.rstrip("\n") + "\nbaselines:")
    assert yaml.safe_load(written)["baselines"] == {"zigzag": {"overlap": 0.2}}
    # a rerun with --resume takes every trial from the record
    monkeypatch.setattr(tb, "episode_trial", lambda *a, **k: pytest.fail("re-evaluated"))
    assert tb.main(argv + ["--resume"]) == 0
    assert json.loads(record.read_text())["cells"][0]["overlap"] == pytest.approx(0.2)
    with pytest.raises(SystemExit) as err:
        tb.main(argv + ["--set", "policy.overlap=0.3"])
    assert err.value.code == 2
