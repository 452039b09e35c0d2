"""Tests for cpp_rl.data: catalog, data-dir resolution, download from a local HTTP server, CLI."""

from __future__ import annotations

import functools
import http.server
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from cpp_rl import data
from cpp_rl.data import SPONGE_FILES, data_file, download, resolve_data_dir, sha256_file, verify
from cpp_rl.errors import CppRLError, DataMissingError

REPO_ROOT = Path(__file__).resolve().parents[1]


def _shared_dir() -> Path | None:
    env = os.environ.get("CPP_RL_DATA")
    if env and (Path(env) / "bowl_ycb.obj").is_file():
        return Path(env)
    shared = REPO_ROOT.parent / "shared" / "datasets" / "sponge"
    return shared if (shared / "bowl_ycb.obj").is_file() else None


SHARED = _shared_dir()
needs_data = pytest.mark.skipif(SHARED is None, reason="SPONGE meshes not available locally")


class _Handler(http.server.SimpleHTTPRequestHandler):
    """Static file handler that records request paths and does not log to stderr."""

    def log_message(self, format, *args):  # noqa: A002 - signature of the base class
        pass

    def do_GET(self):
        self.server.requests.append(self.path)
        super().do_GET()


@pytest.fixture
def serve():
    """Return ``start(root) -> (base_url, requests)``; every server started is shut down after."""
    servers = []

    def start(root: Path):
        handler = functools.partial(_Handler, directory=str(root))
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        server.requests = []
        threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05},
                         daemon=True).start()
        servers.append(server)
        return f"http://127.0.0.1:{server.server_address[1]}/", server.requests

    yield start
    for server in servers:
        server.shutdown()
        server.server_close()


@pytest.fixture
def mirror(tmp_path: Path) -> Path:
    """A folder laid out like the trannguyenle95/sponge repository, holding copies of the files."""
    if SHARED is None:
        pytest.skip("SPONGE meshes not available locally")
    root = tmp_path / "mirror"
    for entry in SPONGE_FILES:
        (root / entry.repo_path).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(SHARED / entry.file, root / entry.repo_path)
    return root


@pytest.fixture(autouse=True)
def _no_proxy(monkeypatch):
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    monkeypatch.setenv("no_proxy", "127.0.0.1,localhost")


def test_catalog():
    names = [f.name for f in SPONGE_FILES]
    assert names == [f"bowl{i}" for i in range(1, 11)] + ["sponge"]
    assert [f.index for f in SPONGE_FILES] == list(range(1, 11)) + [None]
    assert SPONGE_FILES[0].file == "bowl_ycb.obj" and SPONGE_FILES[9].file == "plate_a_shapenet.obj"
    assert all(len(f.sha256) == 64 for f in SPONGE_FILES)
    assert data.file_url("bowl1", "http://x/y/") == "http://x/y/meshes/target_objects/bowl_ycb.obj"
    with pytest.raises(CppRLError, match="bowl10"):
        data.get_entry("bowl11")


@needs_data
def test_checksums_match_shared_files():
    for entry in SPONGE_FILES:
        assert sha256_file(SHARED / entry.file) == entry.sha256, entry.file
    assert all(v == "ok" for v in verify(SHARED).values())


def test_resolve_data_dir_precedence(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv("CPP_RL_DATA", raising=False)
    assert resolve_data_dir() == tmp_path / "xdg" / "cpp_rl" / "data" / "sponge"
    assert data.default_data_dir() == resolve_data_dir()
    monkeypatch.setenv("CPP_RL_DATA", str(tmp_path / "env"))
    assert resolve_data_dir() == tmp_path / "env"
    assert resolve_data_dir(tmp_path / "arg") == tmp_path / "arg"
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert resolve_data_dir("~/d") == tmp_path / "home" / "d"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.delenv("CPP_RL_DATA")
    assert resolve_data_dir() == tmp_path / "home" / ".cache" / "cpp_rl" / "data" / "sponge"


def test_data_file_missing_message(tmp_path):
    with pytest.raises(DataMissingError) as info:
        data_file("bowl1", data_dir=tmp_path)
    msg = str(info.value)
    assert "\n" not in msg
    assert str(tmp_path / "bowl_ycb.obj") in msg
    assert "python -m cpp_rl.data download" in msg and "CPP_RL_DATA" in msg
    assert verify(tmp_path) == {f.name: "missing" for f in SPONGE_FILES}


@needs_data
def test_data_file_found():
    assert data_file("sponge", data_dir=SHARED) == SHARED / "sponge_white.obj"


def test_download_all_and_skip(serve, mirror, tmp_path):
    url, requests = serve(mirror)
    dest = tmp_path / "dest"
    paths = download(dest, base_url=url, progress=False)
    assert paths == [dest / f.file for f in SPONGE_FILES]
    assert len(requests) == len(SPONGE_FILES)
    assert sorted(p.name for p in dest.iterdir()) == sorted(f.file for f in SPONGE_FILES)
    assert all(v == "ok" for v in verify(dest).values())
    assert data_file("bowl10", data_dir=dest) == dest / "plate_a_shapenet.obj"

    requests.clear()
    assert download(dest, base_url=url, progress=False) == paths
    assert requests == []
    download(dest, base_url=url, names=["bowl2"], force=True, progress=False)
    assert requests == ["/meshes/target_objects/plate_ycb.obj"]


def test_download_checksum_mismatch(serve, mirror, tmp_path):
    (mirror / "meshes/target_objects/bowl_d_shapenet.obj").write_bytes(b"v 0 0 0\n")
    url, _ = serve(mirror)
    dest = tmp_path / "dest"
    with pytest.raises(CppRLError) as info:
        download(dest, base_url=url, names=["bowl7", "bowl1"], progress=False)
    msg = str(info.value)
    assert "bowl_d_shapenet.obj" in msg and "checksum" in msg and "\n" not in msg
    assert SPONGE_FILES[6].sha256 in msg
    assert list(dest.iterdir()) == []


def test_download_corrupt_existing_file_is_replaced(serve, mirror, tmp_path):
    url, requests = serve(mirror)
    dest = tmp_path / "dest"
    dest.mkdir()
    (dest / "bowl_ycb.obj").write_bytes(b"garbage")
    assert verify(dest)["bowl1"] == "mismatch"
    download(dest, base_url=url, names=["bowl1"], progress=False)
    assert len(requests) == 1 and verify(dest)["bowl1"] == "ok"


def test_download_404(serve, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    url, _ = serve(empty)
    dest = tmp_path / "dest"
    with pytest.raises(CppRLError) as info:
        download(dest, base_url=url, progress=False)
    msg = str(info.value)
    assert "404" in msg and "bowl_ycb.obj" in msg and url in msg and "\n" not in msg
    assert list(dest.iterdir()) == []


def test_download_unknown_name(tmp_path):
    with pytest.raises(CppRLError, match="known names"):
        download(tmp_path, base_url="http://127.0.0.1:1/", names=["teapot"], progress=False)


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "NO_PROXY": "127.0.0.1,localhost", "no_proxy": "127.0.0.1,localhost"}
    return subprocess.run([sys.executable, "-m", "cpp_rl.data", *args], cwd=REPO_ROOT,
                          capture_output=True, text=True, timeout=120, env=env)


def test_cli_download_and_errors(serve, mirror, tmp_path):
    url, _ = serve(mirror)
    dest = tmp_path / "dest"
    ok = _cli("download", "--dest", str(dest), "--base-url", url)
    assert ok.returncode == 0, ok.stderr
    assert _cli("verify", "--dir", str(dest)).returncode == 0
    assert _cli("path", "--dir", str(dest)).stdout.strip() == str(dest)

    empty = tmp_path / "empty"
    empty.mkdir()
    bad_url, _ = serve(empty)
    for base in (bad_url, "http://127.0.0.1:1/"):
        bad = _cli("download", "--dest", str(tmp_path / "bad"), "--base-url", base)
        assert bad.returncode == 2
        lines = bad.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:"), bad.stderr
        assert "Traceback" not in bad.stderr
    assert list((tmp_path / "bad").iterdir()) == []
    missing = _cli("verify", "--dir", str(tmp_path / "nothing"))
    assert missing.returncode == 2 and missing.stderr.startswith("error:")


def test_download_dest_not_creatable(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(CppRLError, match="cannot create"):
        download(blocker / "sub", base_url="http://127.0.0.1:1/", progress=False)
