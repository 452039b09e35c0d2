"""Trained agents by name (cpp_rl.agents): shipping a run's agent, loading it by name, the
checks on a foreign or altered file, the trained-on warning; training on several objects at
once (train.objects); and the agents shipped in the repository."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
import torch

from cpp_rl.errors import ConfigError
from tests.test_train import TINY, run, train_cfg


@pytest.fixture(scope="module")
def two_object_run(tmp_path_factory):
    """A tiny run on the plate and the disk plate together."""
    path = tmp_path_factory.mktemp("two_objects")
    run(path, "train.objects=[plate,disk_plate]", "logger=none")
    return path


def test_training_on_several_objects_round_robin(two_object_run):
    """train.objects: the envs alternate the objects, every evaluation runs on each of them
    (per-object figures in the history) and the checkpoint records the list."""
    state = torch.load(two_object_run / "checkpoint.pt", weights_only=False)
    assert state["config"]["train"]["objects"] == ["plate", "disk_plate"]
    row = state["history"][-1]
    assert set(row["objects"]) == {"plate", "disk_plate"}
    per = [row["objects"][k]["coverage"] for k in ("plate", "disk_plate")]
    assert row["coverage"] == pytest.approx(np.mean(per))  # same episodes on each
    from cpp_rl.train import Trainer

    tr = Trainer(train_cfg(*TINY, "train.objects=[plate,disk_plate]", "logger=none"),
                 two_object_run / "again")
    assert [g.name for g in tr.geometries] == ["plate", "disk_plate"]
    assert tr.object_index.tolist() == [0, 1, 0, 1]
    assert tr.replay.valid.shape[0] == 2


def test_unknown_training_object_is_a_clear_error(tmp_path):
    from cpp_rl.train import Trainer

    with pytest.raises(ConfigError, match="unknown object 'plat'.*known objects: bowl1"):
        Trainer(train_cfg(*TINY, "train.objects=[plate,plat]"), tmp_path / "r")


def test_ship_and_plan_by_name(two_object_run, tmp_path, monkeypatch, caplog):
    """An agent shipped from best.pt: a small file with its manifest entry, loaded by name
    with the same weights; planning another object warns which ones it was trained on."""
    from cpp_rl.agents import agent_path, known_agents, manifest, ship
    from cpp_rl.policies import make_policy

    zoo = tmp_path / "zoo"
    entry = ship(two_object_run / "best.pt", "duo", command="pytest", folder=zoo)
    assert entry["objects"] == ["plate", "disk_plate"] and entry["command"] == "pytest"
    assert entry["preset"]["algo"] == "sac_cpu" and entry["frames"] > 0
    assert entry["bytes"] == (zoo / "duo.pt").stat().st_size < 5_000_000
    assert json.loads((zoo / "manifest.json").read_text())["agents"]["duo"] == entry
    assert known_agents(zoo) == ["duo"] and manifest(zoo)["duo"]["sha256"] == entry["sha256"]
    shipped = torch.load(zoo / "duo.pt", weights_only=False)
    best = torch.load(two_object_run / "best.pt", weights_only=False)
    assert set(shipped["modules"]) == {"trunk", "actor"} and shipped["kind"] == "cpp_rl.agent"
    for k, v in best["modules"]["actor"].items():
        assert torch.equal(v, shipped["modules"]["actor"][k])

    monkeypatch.setenv("CPP_RL_AGENTS", str(zoo))
    assert agent_path("duo") == zoo / "duo.pt"
    with caplog.at_level(logging.WARNING, logger="cpp_rl.policies.sac"):
        make_policy(train_cfg(*TINY, "policy=sac", "policy.agent=duo"))  # object=plate
    assert not [r for r in caplog.records if "never saw" in r.message]
    with caplog.at_level(logging.WARNING, logger="cpp_rl.policies.sac"):
        make_policy(train_cfg(*TINY, "object=wavy", "policy=sac", "policy.agent=duo"))
    assert any("trained on plate, disk_plate, not on wavy" in r.message for r in caplog.records)


def test_agent_errors_are_one_line(two_object_run, tmp_path, monkeypatch):
    """An unknown name lists the known ones; an altered file fails its checksum; a file that
    is not an agent, or both agent and checkpoint given: one line each."""
    from cpp_rl.agents import ship
    from cpp_rl.policies import make_policy

    zoo = tmp_path / "zoo"
    ship(two_object_run / "best.pt", "duo", folder=zoo)
    monkeypatch.setenv("CPP_RL_AGENTS", str(zoo))

    def fails(match: str, *overrides: str) -> str:
        with pytest.raises(ConfigError, match=match) as err:
            make_policy(train_cfg(*TINY, "policy=sac", *overrides))
        assert "\n" not in str(err.value)
        return str(err.value)

    fails("policy.agent=trio: no such agent; known agents: duo", "policy.agent=trio")
    fails("give one of them", "policy.agent=duo", f"policy.checkpoint={zoo / 'duo.pt'}")
    text = tmp_path / "notes.pt"
    text.write_text("these are\nnot weights\n")
    fails("is not an agent", f"policy.checkpoint={text}")
    with pytest.raises(ConfigError, match="not an agent"):
        ship(text, "notes", folder=zoo)
    with pytest.raises(ConfigError, match="letters, digits"):
        ship(two_object_run / "best.pt", "../escape", folder=zoo)
    with open(zoo / "duo.pt", "ab") as fh:
        fh.write(b"\0")
    fails("does not match its checksum", "policy.agent=duo")


def test_agents_cli_lists_and_ships(two_object_run, tmp_path, capsys):
    from cpp_rl.agents.__main__ import main

    zoo = tmp_path / "zoo"
    assert main(["ship", str(two_object_run / "best.pt"), "--name", "duo",
                 "--folder", str(zoo)]) == 0
    assert "shipped duo" in capsys.readouterr().out
    assert main(["ship", str(tmp_path / "missing.pt"), "--name", "x",
                 "--folder", str(zoo)]) == 2
    assert "does not exist" in capsys.readouterr().err


# ----------------------------------------------------------------- the shipped agents
def shipped() -> dict:
    from cpp_rl.agents import AGENTS_DIR, manifest

    return manifest(AGENTS_DIR)


def test_shipped_agents_are_small_and_intact():
    """Every agent of cpp_rl/agents: its file matches its checksum, stays under 5 MB (all of
    them under 40 MB), names its objects, preset, frames, minutes, revision and command."""
    from cpp_rl.agents import AGENTS_DIR, agent_path
    from cpp_rl.policies.sac import load_agent

    entries = shipped()
    if not entries:
        pytest.skip("no agents shipped")
    total = 0
    for name, e in entries.items():
        path = agent_path(name, AGENTS_DIR)
        total += path.stat().st_size
        assert path.stat().st_size == e["bytes"] < 5_000_000, name
        assert e["objects"] and e["frames"] > 0 and e["train_minutes"] > 0, name
        assert e["code_revision"] and e["command"], name
        _, cfg = load_agent(path)
        assert (cfg["train"]["objects"] or [cfg["object"]["name"]]) == e["objects"], name
    assert total < 40_000_000
    assert {f"bowl{i}" for i in range(1, 11)} | {"generalist"} <= set(entries)


def test_results_table_rl_rows_from_shipped_agents_and_reuse(two_object_run, tmp_path,
                                                             monkeypatch):
    """results_table's sac row plans each object with its own shipped agent, the generalist
    row with the generalist; --reuse takes an earlier table's cells instead of running them."""
    from benchmarks.paper import results_table as rt
    from cpp_rl.agents import ship

    zoo = tmp_path / "zoo"
    for name in ("plate", "generalist"):
        ship(two_object_run / "best.pt", name, folder=zoo)
    monkeypatch.setenv("CPP_RL_AGENTS", str(zoo))
    assert "policy.agent=plate" in rt.overrides_for("plate", "sac", "footprint", None, [])
    assert "policy.agent=generalist" in rt.overrides_for("plate", "generalist", "footprint",
                                                         None, [])
    assert "no shipped agent 'wavy'" in rt.availability("sac", None, "wavy")
    out = tmp_path / "a"
    args = ["--objects", "plate", "--methods", "zigzag", "sac", "generalist", "--contact",
            "footprint", "--set", "env.max_steps=30", "--no-progress"]
    assert rt.main([*args, "--out", str(out)]) == 0
    first = {c["method"]: c for c in json.loads((out / "results.json").read_text())["cells"]}
    assert set(first) == {"zigzag", "sac", "generalist"}
    assert all("error" not in c for c in first.values())
    assert first["generalist"]["policy"] == "sac" and first["sac"]["n_steps"] <= 30
    assert "RL (ours, generalist)" in (out / "table1.md").read_text()
    again = tmp_path / "b"
    assert rt.main([*args, "--out", str(again), "--reuse", str(out / "results.json")]) == 0
    res = json.loads((again / "results.json").read_text())
    assert sorted(res["reused"]["cells"]) == ["plate/generalist", "plate/sac", "plate/zigzag"]
    assert not (again / "cells").exists()  # nothing was run
    assert {c["method"]: c["path_length_m"] for c in res["cells"]} == \
        {m: c["path_length_m"] for m, c in first.items()}
    # --resume reuses a cell measured with this simulation code, and runs a stale one again
    cell = out / "cells" / "plate" / "zigzag" / "metrics.json"
    stale = json.loads(cell.read_text())
    assert stale["sim_digest"] == rt.code_version()["sim_digest"]
    cell.write_text(json.dumps({**stale, "sim_digest": "older", "path_length_m": -1.0}))
    other = out / "cells" / "plate" / "sac" / "metrics.json"
    before = other.stat().st_mtime_ns
    assert rt.main([*args, "--out", str(out), "--resume"]) == 0
    assert json.loads(cell.read_text())["path_length_m"] == first["zigzag"]["path_length_m"]
    assert other.stat().st_mtime_ns == before


def test_plan_with_a_shipped_agent_by_name(tmp_path):
    """`cpp_rl.plan policy=sac policy.agent=NAME` plans with a shipped agent on its object; on
    an object it was not trained on it says which one it was trained on."""
    import os
    import subprocess
    import sys

    from tests.test_train import REPO

    own = sorted(n for n, e in shipped().items() if e["objects"] == [n])  # one-object agents
    if not own:
        pytest.skip("no per-object agent shipped")
    name = own[0]
    env = {**os.environ, "PYTHONPATH": str(REPO)}

    def plan(*args):
        return subprocess.run([sys.executable, "-m", "cpp_rl.plan", "policy=sac",
                               "contact=footprint", "policy.max_steps=20", *args], cwd=REPO,
                              env=env, capture_output=True, text=True, timeout=300, check=False)

    res = plan(f"object={name}", f"policy.agent={name}", f"out={tmp_path / 'a'}")
    assert res.returncode == 0, res.stderr[-2000:]
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert m["policy"] == "sac" and 0 < m["n_steps"] <= 20 and m["coverage"] > 0.05
    assert "never saw" not in res.stderr
    res = plan("object=plate", f"policy.agent={name}", f"out={tmp_path / 'b'}")
    assert res.returncode == 0 and f"trained on {name}, not on plate" in res.stderr


def test_equal_coverage_sums_over_the_objects_the_agent_reaches():
    """Hand-checked: the agent reaches 95 % on a (0.2 m) but not on b; zigzag needs 0.4 m on a
    and 0.6 m on b: the sum over the agent's objects is 0.40 for zigzag, 0.20 (0.50x) for it."""
    from benchmarks.paper import results_table as rt

    cells = {("a", "zigzag"): {"length_to_95_m": 0.4, "s_dgamma_rad": 8.0},
             ("b", "zigzag"): {"length_to_95_m": 0.6, "s_dgamma_rad": 9.0},
             ("a", "sac"): {"length_to_95_m": 0.2, "s_dgamma_rad": 6.0},
             ("b", "sac"): {"length_to_95_m": None, "s_dgamma_rad": 30.0}}
    text = rt.equal_coverage(["a", "b"], ["zigzag", "sac"], cells)
    assert "| b | 0.60 | — |" in text
    assert "| **sum over the 1 objects RL (ours, per object) reaches** | 0.40 (0.50x) | 0.20 |" \
        in text
    # the yaw change on the same object a: 6 against zigzag's 8 (0.75x)
    assert "| **sum over the 1 objects RL (ours, per object) reaches** | 8.0 (0.75x) | 6.0 |" \
        in text
    assert rt.equal_coverage(["a"], ["zigzag"], cells) == ""
