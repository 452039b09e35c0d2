"""Bad input fails before any work, with one line naming the key, the value and the fix.

The output locations (``out=`` of plan, inspect and render), the checkpoint of ``policy=sac``
and the config values the schema checks, in process (the functions that check them), and through
the command line where the exit code 2 and the single ``error:`` line are the point. Also: the
all-or-nothing write on a mount point, and cache files readable by others.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cpp_rl.errors import ConfigError
from cpp_rl.io import (TEMP_PREFIX, atomic_dir, atomic_file, check_output_file,
                       make_output_dir, save_npz_atomic)
from tests.conftest import REPO, compose_cfg

ROOT = os.geteuid() == 0


def _mount_tmpfs(point: Path, *options: str) -> str | None:
    """Mount a small tmpfs on ``point``; the reason it cannot be done, or None."""
    if shutil.which("mount") is None:
        return "no mount command"
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", ",".join(("size=16m", *options)),
                          "tmpfs", str(point)], capture_output=True, text=True)
    return None if res.returncode == 0 else f"mount -t tmpfs refused: {res.stderr.strip()}"


@contextlib.contextmanager
def _tmpfs(point: Path, *options: str):
    point.mkdir(parents=True, exist_ok=True)
    reason = _mount_tmpfs(point, *options)
    if reason:
        pytest.skip(f"this machine cannot mount a file system here ({reason})")
    try:
        yield point
    finally:
        subprocess.run(["umount", str(point)], capture_output=True)


@contextlib.contextmanager
def _location(kind: str, base: Path):
    """An output location of ``kind`` under ``base``; yields (out, the text the error names)."""
    if kind == "existing file":
        (base / "file.txt").write_text("keep me\n")
        yield base / "file.txt", "is an existing file"
    elif kind == "under a file":
        (base / "file.txt").write_text("keep me\n")
        yield base / "file.txt" / "sub", "is under the file"
    elif kind == "read-only mount":
        with _tmpfs(base / "ro", "ro") as point:
            yield point / "new" / "deep", "Read-only file system"
    elif kind == "read-only mount point itself":
        with _tmpfs(base / "ro", "ro") as point:
            yield point, "Read-only file system"
    elif kind == "mode 0500 folder":
        if ROOT:
            pytest.skip("running as root, which writes into a mode 0500 folder (the read-only "
                        "mount cases cover root)")
        d = base / "locked"
        d.mkdir()
        d.chmod(0o500)
        try:
            yield d / "sub", "Permission denied"
        finally:
            d.chmod(0o700)
    elif kind == "immutable folder":
        d = base / "immutable"
        d.mkdir()
        res = subprocess.run(["chattr", "+i", str(d)], capture_output=True, text=True) \
            if shutil.which("chattr") else None
        if res is None or res.returncode != 0:
            pytest.skip("chattr +i is not available here (needs root and a file system with "
                        f"attributes): {res.stderr.strip() if res else 'no chattr'}")
        try:
            yield d, "Operation not permitted"
        finally:
            subprocess.run(["chattr", "-i", str(d)], capture_output=True)
    else:
        raise ValueError(kind)


def _tree(base: Path) -> list[tuple[str, bytes | None]]:
    return sorted((str(p.relative_to(base)), p.read_bytes() if p.is_file() else None)
                  for p in base.rglob("*"))


LOCATIONS = ["existing file", "under a file", "read-only mount", "read-only mount point itself",
             "mode 0500 folder", "immutable folder"]


@pytest.mark.parametrize("kind", LOCATIONS)
def test_bad_output_location_fails_before_the_work(kind, tmp_path):
    with _location(kind, tmp_path) as (out, needle):
        before = _tree(tmp_path)
        with pytest.raises(ConfigError) as err:
            with atomic_dir(out):
                pytest.fail("the work started although out cannot be written")
        msg = str(err.value)
        assert msg.startswith(f"out={out} ") and needle in msg and "give out" in msg, msg
        assert "\n" not in msg
        assert _tree(tmp_path) == before  # nothing left behind
        with pytest.raises(ConfigError) as err:  # the render's single file alike
            check_output_file(out / "render.png")
        msg = str(err.value)
        file_needle = "is under the file" if needle == "is an existing file" else needle
        assert msg.startswith(f"out={out / 'render.png'} ") and file_needle in msg, msg
        assert "give out a file in a folder" in msg, msg
        assert _tree(tmp_path) == before


@pytest.mark.parametrize("kind", ["existing file", "read-only mount"])
@pytest.mark.parametrize("how", ["cache_dir", "CPP_RL_CACHE"])
def test_unwritable_cache_folder_fails_before_the_work(kind, how, tmp_path, monkeypatch):
    from cpp_rl.io import check_cache_dir

    with _location(kind, tmp_path) as (cache, needle):
        before = _tree(tmp_path)
        if how == "CPP_RL_CACHE":
            monkeypatch.setenv("CPP_RL_CACHE", str(cache))
        with pytest.raises(ConfigError) as err:
            check_cache_dir(str(cache) if how == "cache_dir" else None)
        msg = str(err.value)
        assert msg.startswith(f"{how}={cache} ") and needle in msg, msg
        assert msg.endswith("or set use_cache=false"), msg
        assert _tree(tmp_path) == before
    check_cache_dir(str(tmp_path / "new" / "cache"))  # can be made: fine, and not made
    assert not (tmp_path / "new").exists()


def test_sponge_model_output_is_checked_before_training(tmp_path, capsys):
    from cpp_rl.policies.sponge.__main__ import main

    (tmp_path / "f.txt").write_text("keep me\n")
    assert main(["train", "--epochs", "1", "--out", str(tmp_path / "f.txt" / "m.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: --out={tmp_path}/f.txt/m.pt is under the file {tmp_path}/f.txt, not "
                   f"a folder; give --out a file in a folder, or move the file away"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.txt"]


def test_output_folder_of_render_is_not_a_file_name(tmp_path):
    (tmp_path / "a.png").mkdir()
    with pytest.raises(ConfigError, match=r"out=.*a\.png is an existing folder; give out a file"):
        check_output_file(tmp_path / "a.png")
    check_output_file(tmp_path / "new" / "b.png")  # a folder that can be made: fine, not made
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]


def _write_two(tmp: Path) -> None:
    (tmp / "metrics.json").write_text("{}\n")
    np.savez_compressed(tmp / "episode.npz", x=np.arange(3))


@pytest.mark.parametrize("where", ["new folder", "existing folder", "mount point",
                                   "new folder on a mount"])
def test_all_or_nothing_write(where, tmp_path):
    """Outputs land in ``out`` on success, on any writable location (a mount point, whose
    parent is another file system, included); on failure nothing is added."""
    with contextlib.ExitStack() as stack:
        if where == "new folder":
            out = tmp_path / "a" / "b"
        elif where == "existing folder":
            out = tmp_path / "old"
            out.mkdir()
            (out / "metrics.json").write_text("old\n")
            (out / "notes.txt").write_text("mine\n")
        else:
            point = stack.enter_context(_tmpfs(tmp_path / "mnt"))
            assert os.stat(point).st_dev != os.stat(tmp_path).st_dev
            out = point if where == "mount point" else point / "run"
        before = _tree(tmp_path)
        with pytest.raises(RuntimeError):
            with atomic_dir(out) as tmp:
                _write_two(tmp)
                raise RuntimeError("the work failed")
        assert _tree(tmp_path) == before  # nothing added, old files kept

        with atomic_dir(out) as tmp:
            assert tmp.parent == out and os.stat(tmp).st_dev == os.stat(out).st_dev
            _write_two(tmp)
        names = sorted(p.name for p in out.iterdir())
        expected = ["episode.npz", "metrics.json"] + (["notes.txt"] if "existing" in where
                                                      else [])
        assert names == expected  # and no hidden temporary folder
        assert (out / "metrics.json").read_text() == "{}\n"
        assert not any(p.name.startswith(TEMP_PREFIX) for p in tmp_path.rglob("*"))


def test_a_folder_in_the_way_stops_the_write_before_any_move(tmp_path):
    out = tmp_path / "run"
    (out / "metrics.json").mkdir(parents=True)
    with pytest.raises(ConfigError, match=r"holds a folder metrics\.json/.*move that folder"):
        with atomic_dir(out) as tmp:
            _write_two(tmp)
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]
    assert make_output_dir(out) == [] and make_output_dir(tmp_path / "x" / "y") == [
        tmp_path / "x", tmp_path / "x" / "y"]


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_cache_files_get_the_mode_of_a_normal_file(umask, mode, tmp_path):
    old = os.umask(umask)
    try:
        save_npz_atomic(tmp_path / "cache" / "raster-x.npz", a=np.zeros(3))
        with atomic_file(tmp_path / "cache" / "model.pt") as tmp:
            torch.save({"a": 1}, tmp)
        plain = tmp_path / "plain"
        plain.write_text("x")
    finally:
        os.umask(old)
    for name in ("raster-x.npz", "model.pt"):
        assert stat.S_IMODE((tmp_path / "cache" / name).stat().st_mode) == mode, name
    assert stat.S_IMODE(plain.stat().st_mode) == mode
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == ["model.pt", "raster-x.npz"]
    assert np.load(tmp_path / "cache" / "raster-x.npz")["a"].shape == (3,)


@pytest.fixture
def checkpoints(tmp_path):
    (tmp_path / "notes.txt").write_text("not a checkpoint\n")
    (tmp_path / "empty.pt").write_bytes(b"")
    (tmp_path / "run").mkdir()
    (tmp_path / "emptydir").mkdir()
    torch.save({"modules": {}, "config": {}}, tmp_path / "run" / "checkpoint.pt")
    torch.save({"weights": 1}, tmp_path / "other.pt")
    return tmp_path


CHECKPOINTS = {
    "text file": ("notes.txt", "cannot be read as a checkpoint (UnpicklingError"),
    "empty file": ("empty.pt", "cannot be read as a checkpoint"),
    "run folder": ("run", "is a folder, not a checkpoint file; give the file inside it, "
                          "policy.checkpoint={d}/run/checkpoint.pt"),
    "empty folder": ("emptydir", "is a folder, not a checkpoint file; give the checkpoint.pt"),
    "missing": ("missing.pt", "does not exist; give the checkpoint.pt"),
    "another pickle": ("other.pt", "is not a cpp_rl.train checkpoint"),
    "another version": ("run/checkpoint.pt", "does not match this version's model (KeyError"),
}


@pytest.mark.parametrize("case", list(CHECKPOINTS))
def test_bad_checkpoint_is_one_line(case, checkpoints):
    from cpp_rl.policies.sac import load_agent

    name, needle = CHECKPOINTS[case]
    with pytest.raises(ConfigError) as err:
        load_agent(checkpoints / name)
    msg = str(err.value)
    assert msg.startswith(f"policy.checkpoint={checkpoints / name} "), msg
    assert needle.format(d=checkpoints) in msg and "\n" not in msg, msg


CONFIG = {
    "uv.resolution=0": "uv.resolution=0 is not a raster size; give the pixels per side",
    "uv.resolution=-4": "uv.resolution=-4 is not a raster size",
    "uv.supersample=0": "uv.supersample=0 must be an integer >= 1",
    "env.speed=-1": "env.speed=-1.0 must be positive (the step length, in UV units), e.g. "
                    "env.speed=0.02",
    "env.speed=0": "env.speed=0.0 must be positive",
    "env.num_envs=0": "env.num_envs=0 must be an integer >= 1 (envs stepping together), e.g. "
                      "env.num_envs=16",
    "env.max_steps=0": "env.max_steps=0 must be an integer >= 1 (steps an episode may take), "
                       "e.g. env.max_steps=1000",
}


@pytest.mark.parametrize("override", list(CONFIG))
def test_bad_value_names_key_value_and_fix(override):
    with pytest.raises(ConfigError) as err:
        compose_cfg(override)
    assert str(err.value) == CONFIG[override] or str(err.value).startswith(CONFIG[override])


# ------------------------------------------------------------- through the command line
def _cli(module: str, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", module, *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=240)


CLI = {
    "plan out=file": ("cpp_rl.plan", ["policy=zigzag", "contact=footprint", "out={d}/f.txt"],
                      "out={d}/f.txt is an existing file"),
    "inspect out=file": ("cpp_rl.inspect", ["out={d}/f.txt"], "out={d}/f.txt is an existing "
                                                              "file"),
    "plan checkpoint=text": ("cpp_rl.plan", ["policy=sac", "policy.checkpoint={d}/f.txt",
                                             "out={d}/out"],
                             "policy.checkpoint={d}/f.txt is not an agent"),
    "inspect uv.resolution=0": ("cpp_rl.inspect", ["uv.resolution=0", "out={d}/out"],
                                "uv.resolution=0 is not a raster size"),
}


@pytest.mark.parametrize("case", list(CLI))
def test_cli_exit_2_one_line_before_the_work(case, tmp_path):
    module, args, needle = CLI[case]
    (tmp_path / "f.txt").write_text("keep me\n")
    before = _tree(tmp_path)
    res = _cli(module, "object=plate", *[a.format(d=tmp_path) for a in args])
    assert res.returncode == 2, (res.returncode, res.stderr)
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and needle.format(d=tmp_path) in errors[0], res.stderr
    assert "Traceback" not in res.stderr + res.stdout
    assert "building the geometry" not in res.stderr + res.stdout  # failed before the work
    assert _tree(tmp_path) == before  # nothing left behind
