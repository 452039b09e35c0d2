"""Files: the on-disk cache, content hashes, and outputs written all-or-nothing.

Every file written here gets the mode of a file a user creates (``0666`` less the umask: ``0644``
under umask 022), so a cache shared by several users stays readable to all of them.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import secrets
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from cpp_rl.errors import ConfigError, CppRLError

CACHE_ENV = "CPP_RL_CACHE"
TEMP_PREFIX = ".cpp_rl-tmp-"  # the hidden temporary folder atomic_dir keeps inside its target


def git_commit() -> str | None:
    """The checkout's HEAD commit, ``+modified`` appended when tracked files differ from it, or
    None outside a git checkout (the record of which code trained an agent or measured a
    figure)."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("+modified" if dirty.strip() else "")


def cache_root(cache_dir: str | os.PathLike | None = None) -> Path:
    """The cache folder: ``cache_dir`` > ``$CPP_RL_CACHE`` > ``$XDG_CACHE_HOME/cpp_rl``."""
    if cache_dir:
        return Path(cache_dir).expanduser()
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "cpp_rl"


def digest(*parts: Any) -> str:
    """SHA-256 (hex, 20 chars) of arrays, bytes and JSON-able values, in order."""
    h = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            h.update(str((part.dtype.str, part.shape)).encode())
            h.update(np.ascontiguousarray(part).tobytes())
        elif isinstance(part, bytes):
            h.update(part)
        else:
            h.update(json.dumps(part, sort_keys=True, default=str).encode())
        h.update(b"\0")
    return h.hexdigest()[:20]


def new_temp_file(directory: str | os.PathLike, prefix: str = "", suffix: str = "") -> Path:
    """Create an empty file with a fresh name in ``directory`` and return its path.

    Unlike :func:`tempfile.mkstemp` (mode 0600) the file gets the mode ``open()`` gives a new
    file: ``0666`` less the umask.
    """
    for _ in range(100):
        path = Path(directory) / f"{prefix}{secrets.token_hex(6)}{suffix}"
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            continue
        return path
    raise FileExistsError(errno.EEXIST, f"no free temporary name in {directory}")


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path`` (same folder, so the same file system) to write;
    rename it onto ``path`` only if the block succeeds, remove it otherwise."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = new_temp_file(path.parent, prefix=f".{path.name}.", suffix=".tmp" + path.suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def save_npz_atomic(path: Path, **arrays: Any) -> None:
    """``np.savez`` into a temporary file next to ``path``, then rename it into place."""
    with atomic_file(path) as tmp:  # its name ends in .npz: np.savez keeps it
        np.savez(tmp, **arrays)


def _make_dirs(folder: Path, key: str, value: Path, fix: str, tail: str = "") -> list[Path]:
    """Make ``folder`` and its missing parents, check it can be written; the folders made."""
    missing: list[Path] = []
    p = folder
    while not p.exists() and not p.is_symlink() and p != p.parent:
        missing.append(p)
        p = p.parent
    if not p.is_dir():
        what = "an existing file" if p == value else f"under the file {p}"
        raise ConfigError(f"{key}={value} is {what}, not a folder; give {key} {fix}, or move "
                          f"the file away{tail}")
    made: list[Path] = []
    where = p
    try:
        for d in reversed(missing):
            d.mkdir()
            made.append(d)
        where = folder
        new_temp_file(folder, prefix=TEMP_PREFIX, suffix=".probe").unlink()
    except OSError as err:
        remove_made_dirs(made)
        raise ConfigError(f"{key}={value} is not writable ({where}: {err.strerror or err}); "
                          f"give {key} {fix} you can write to{tail}") from None
    return made


def make_output_dir(out: str | os.PathLike, key: str = "out") -> list[Path]:
    """Make the output folder ``out`` (and missing parents) and check it can be written.

    Returns the folders it created, outermost first (for :func:`remove_made_dirs`). Raises
    :class:`ConfigError` naming ``key`` and ``out`` when ``out`` or one of its parents is a
    file, or a folder cannot be made or written (read-only file system, permissions, an
    immutable folder); then nothing is left behind.
    """
    out = Path(out).expanduser()
    return _make_dirs(out, key, out, "a folder (new or existing)")


def remove_made_dirs(made: list[Path]) -> None:
    """Remove the folders :func:`make_output_dir` made, innermost first, those still empty."""
    for d in reversed(made):
        with contextlib.suppress(OSError):
            d.rmdir()


def check_output_file(out: str | os.PathLike, key: str = "out") -> None:
    """Check, without leaving anything behind, that the file ``out`` can be written: it is not a
    folder, and its folder exists or can be made and is writable (:class:`ConfigError` naming
    ``key`` and ``out`` otherwise)."""
    out = Path(out).expanduser()
    if out.is_dir():
        raise ConfigError(f"{key}={out} is an existing folder; give {key} a file name")
    remove_made_dirs(_make_dirs(out.parent, key, out, "a file in a folder"))


def check_cache_dir(cache_dir: str | os.PathLike | None = None) -> None:
    """Check, without leaving anything behind, that the cache folder (:func:`cache_root`)
    exists or can be made and is writable; :class:`ConfigError` naming ``cache_dir`` (or
    ``$CPP_RL_CACHE`` when that chose it) otherwise."""
    key = "cache_dir" if cache_dir or not os.environ.get(CACHE_ENV) else CACHE_ENV
    root = cache_root(cache_dir)
    remove_made_dirs(_make_dirs(root, key, root, "a folder", ", or set use_cache=false"))


@contextlib.contextmanager
def atomic_dir(out: str | os.PathLike, key: str = "out") -> Iterator[Path]:
    """Write outputs into a temporary folder; move them into ``out`` only if the block succeeds.

    Entering checks ``out`` (:func:`make_output_dir`: a folder that exists or can be made,
    writable; :class:`ConfigError` naming ``key`` otherwise), so enter it before the work.
    The temporary folder is a hidden one inside ``out`` itself, on ``out``'s own file system
    (a mount point included), and the files are moved into place by renames within it. On an
    exception nothing is added to ``out`` (an existing ``out`` keeps its old files) and the
    folders made for it are removed.
    """
    out = Path(out).expanduser()
    made = make_output_dir(out, key)
    try:
        tmp = Path(tempfile.mkdtemp(dir=out, prefix=TEMP_PREFIX))
    except OSError as err:
        remove_made_dirs(made)
        raise ConfigError(f"{key}={out} is not writable ({out}: {err.strerror or err}); give "
                          f"{key} a folder you can write to") from None
    try:
        yield tmp
        items = sorted(tmp.iterdir())
        for item in items:  # a folder in the way would stop the moves half-way: refuse first
            if (out / item.name).is_dir():
                raise ConfigError(f"{key}={out} holds a folder {item.name}/ where the output "
                                  f"{item.name} goes; move that folder away")
        for item in items:
            os.replace(item, out / item.name)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        remove_made_dirs(made)
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")


def write_csv(path: str | os.PathLike, table, columns, fmt: str = "%.17g") -> None:
    """Write the rows of ``table`` (N, len(columns)) under a header of ``columns``, atomically
    (:func:`atomic_file`)."""
    import numpy as np

    with atomic_file(path) as tmp, open(tmp, "w") as f:
        np.savetxt(f, table, fmt=fmt, delimiter=",", header=",".join(columns), comments="")


def read_csv(path: str | os.PathLike, columns, missing: str) -> dict:
    """Read a file of :func:`write_csv` with the header ``columns``: column name -> (N,) float
    array. ``missing``: the fix a missing file's error names."""
    import numpy as np

    path = Path(path)
    if not path.is_file():
        raise CppRLError(f"'{path}' not found; {missing}")
    with open(path) as f:
        header = f.readline().strip().split(",")
        if tuple(header) != tuple(columns):
            raise CppRLError(f"'{path}' has header {header}; expected {','.join(columns)}")
        table = np.loadtxt(f, delimiter=",", ndmin=2).reshape(-1, len(columns))
    return {name: table[:, i] for i, name in enumerate(columns)}

