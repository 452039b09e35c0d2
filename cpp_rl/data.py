"""The SPONGE dataset meshes: catalog, location, download and verification.

The ten target meshes of the SPONGE dataset (Le et al. 2023, repository ``trannguyenle95/sponge``)
and its sponge mesh are not part of this repository. They are read from a data directory, chosen
by :func:`resolve_data_dir` (argument or config key ``data_dir`` > env ``CPP_RL_DATA`` > the cache
folder of :func:`default_data_dir`), and fetched into it with::

    python -m cpp_rl.data download [--dest DIR] [--base-url URL] [--force] [--only NAME ...]
    python -m cpp_rl.data verify [--dir DIR]
    python -m cpp_rl.data path [--dir DIR]

(the command line is :func:`main`).
"""

from __future__ import annotations

import hashlib
import http.client
import logging
import os
import shlex
import sys
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from tqdm import tqdm

from cpp_rl.errors import CppRLError, DataMissingError

logger = logging.getLogger(__name__)

DEFAULT_BASE_URL = "https://github.com/trannguyenle95/sponge/raw/HEAD/"
ENV_VAR = "CPP_RL_DATA"
_CHUNK = 1 << 16


@dataclass(frozen=True)
class DataFile:
    """One file of the catalog: project name, file name, path in the repository, SHA-256."""

    name: str
    file: str
    repo_path: str
    sha256: str
    index: int | None
    description: str


_TARGETS = (  # (file, sha256 of the published file, kind), in the SPONGE object order 1-10
    ("bowl_ycb.obj", "5fd8b015f937c404e00b07ec3519080fa5f5d60f54eda4cf79d0c391b171c28f",
     "YCB bowl"),
    ("plate_ycb.obj", "24de66454a94a2a630253767222019e31bb2e57455ad132faf1a87cb862f95cb",
     "YCB plate"),
    ("bowl_shapenet.obj", "86cc7877c69213036e0e09137d8b3f154f055654dcd9f4881b4ef96bed02f10a",
     "ShapeNet bowl"),
    ("bowl_a_shapenet.obj", "fda37079e89c350d65f3249aef19e17fe7d5987df8d99916e4d5f216e264ee8f",
     "ShapeNet bowl a"),
    ("bowl_b_shapenet.obj", "f0a8b2169f1d20975a14dc92e9fde09509ec4372fcf21cb0b3faf4b95e463062",
     "ShapeNet bowl b"),
    ("bowl_c_shapenet.obj", "dd42901e3d9b6f38f6053e255a2178417f2d4cd6cad0599f36de45f1c5b73e2a",
     "ShapeNet bowl c"),
    ("bowl_d_shapenet.obj", "214a6dcd686698a8d9766e040723048bc7817a8a9b5f0b8c1c0d8c4b37816a75",
     "ShapeNet bowl d"),
    ("bowl_e_shapenet.obj", "a5554b3829fc3f77e8f1b2d68c4a2297cc902dad59f16f9a914b9efddfb4082d",
     "ShapeNet bowl e"),
    ("bowl_f_shapenet.obj", "7f086a0cce0b1390d032f64cc0b09816d765abb586fa90a7641ad80c8d9b006d",
     "ShapeNet bowl f"),
    ("plate_a_shapenet.obj", "2fecd46293a5281c67ad1a18295a32839180187945f74cf7c528b29e5ec7a9b4",
     "ShapeNet plate a"),
)
SPONGE_FILES: tuple[DataFile, ...] = tuple(
    DataFile(f"bowl{i}", file, f"meshes/target_objects/{file}", sha, i, f"Object {i} ({kind})")
    for i, (file, sha, kind) in enumerate(_TARGETS, start=1)
) + (
    DataFile("sponge", "sponge_white.obj", "raw_meshes/sponge_white/sponge_white.obj",
             "b3a7cd0e7456f328bf8bb98c7f52b58d22c281147bd2a0442cb8823e6142accd", None,
             "Sponge (white)"),
)
_BY_NAME = {f.name: f for f in SPONGE_FILES}


def get_entry(name: str) -> DataFile:
    """Return the catalog entry called `name` (``bowl1`` ... ``bowl10``, ``sponge``).

    Raises
    ------
    CppRLError
        If `name` is not in the catalog; the message lists the known names.
    """
    try:
        return _BY_NAME[name]
    except KeyError:
        known = ", ".join(_BY_NAME)
        raise CppRLError(f"unknown SPONGE data file {name!r}; known names: {known}") from None


def file_url(name: str, base_url: str = DEFAULT_BASE_URL) -> str:
    """Return the download URL of catalog file `name` under `base_url`."""
    return base_url.rstrip("/") + "/" + get_entry(name).repo_path


def default_data_dir() -> Path:
    """Return ``$XDG_CACHE_HOME/cpp_rl/data/sponge`` (``~/.cache`` when the variable is unset)."""
    cache = os.environ.get("XDG_CACHE_HOME") or "~/.cache"
    return Path(cache).expanduser() / "cpp_rl" / "data" / "sponge"


def resolve_data_dir(data_dir: str | os.PathLike | None = None) -> Path:
    """Return the data directory: `data_dir` if given, else env ``CPP_RL_DATA``, else the default.

    Parameters
    ----------
    data_dir : str or os.PathLike, optional
        Explicit folder (e.g. the config key ``data_dir``); ``~`` is expanded.
    """
    if data_dir is not None and str(data_dir) != "":
        return Path(data_dir).expanduser()
    env = os.environ.get(ENV_VAR)
    return Path(env).expanduser() if env else default_data_dir()


def download_command(folder: Path) -> str:
    return f"python -m cpp_rl.data download --dest {shlex.quote(str(folder))}"


def data_file(name: str, data_dir: str | os.PathLike | None = None) -> Path:
    """Return the path of catalog file `name` in the data directory.

    Raises
    ------
    DataMissingError
        If the file is not there; the one-line message gives the path and the download command.
    CppRLError
        If `name` is unknown.
    """
    entry = get_entry(name)
    folder = resolve_data_dir(data_dir)
    path = folder / entry.file
    if not path.is_file():
        raise DataMissingError(
            f"SPONGE mesh {entry.name!r} ({entry.description}) not found: expected {path}; "
            f"fetch it with `{download_command(folder)}`, or point {ENV_VAR} (or data_dir=) at a "
            f"folder that holds the SPONGE .obj files")
    return path


def sha256_file(path: str | os.PathLike) -> str:
    """Return the hex SHA-256 digest of the file at `path`."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _fetch(entry: DataFile, url: str, dest: Path, timeout: float) -> Path:
    """Stream `url` into a temporary file in `dest`, check its SHA-256, move it into place."""
    target = dest / entry.file
    from cpp_rl.io import new_temp_file  # (a normal file's mode, not mkstemp's 0600)

    tmp = new_temp_file(dest, prefix=f".{entry.file}.", suffix=".part")
    try:
        digest = hashlib.sha256()
        with open(tmp, "wb") as out:
            try:
                with urllib.request.urlopen(url, timeout=timeout) as resp:
                    for chunk in iter(lambda: resp.read(_CHUNK), b""):
                        digest.update(chunk)
                        out.write(chunk)
            except (urllib.error.URLError, http.client.HTTPException, OSError, ValueError) as exc:
                raise CppRLError(
                    f"download of {entry.file} from {url} failed: {exc}; check the network "
                    f"connection and --base-url, or copy the file into {dest} by hand") from None
        got = digest.hexdigest()
        if got != entry.sha256:
            raise CppRLError(
                f"checksum mismatch for {entry.file} from {url}: expected sha256 {entry.sha256}, "
                f"got {got}; the download was discarded; retry, or check that --base-url serves "
                f"the trannguyenle95/sponge files")
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    return target


def download(dest: str | os.PathLike | None = None, base_url: str = DEFAULT_BASE_URL,
             names: Iterable[str] | None = None, force: bool = False, timeout: float = 60.0,
             progress: bool = True) -> list[Path]:
    """Download catalog files into `dest`, verifying each SHA-256.

    Parameters
    ----------
    dest : str or os.PathLike, optional
        Target folder (created if needed); default :func:`resolve_data_dir`.
    base_url : str
        URL of the repository root; a file's URL is ``base_url.rstrip('/') + '/' + repo_path``.
    names : str or iterable of str, optional
        Catalog name(s) to fetch; default all.
    force : bool
        Re-download files that are already present with the right checksum.
    timeout : float
        Socket timeout in seconds per request.
    progress : bool
        Show a tqdm progress bar over the files.

    Returns
    -------
    list of Path
        The paths of the requested files (downloaded or already present).

    Raises
    ------
    CppRLError
        On an unknown name, a network/HTTP error or a checksum mismatch; nothing partial is left.
    """
    if isinstance(names, str):
        names = [names]
    entries = [get_entry(n) for n in names] if names is not None else list(SPONGE_FILES)
    folder = resolve_data_dir(dest)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CppRLError(f"cannot create the data folder {folder}: {exc}; choose another folder "
                         f"with --dest (or dest=)") from None
    paths = []
    for entry in tqdm(entries, desc="SPONGE meshes", unit="file", disable=not progress):
        target = folder / entry.file
        if not force and target.is_file() and sha256_file(target) == entry.sha256:
            logger.info("%s already present at %s", entry.file, target)
        else:
            url = file_url(entry.name, base_url)
            logger.info("downloading %s from %s", entry.file, url)
            _fetch(entry, url, folder, timeout)
        paths.append(target)
    return paths


def verify(data_dir: str | os.PathLike | None = None) -> dict[str, str]:
    """Return, per catalog name, ``"ok"``, ``"missing"`` or ``"mismatch"`` (wrong SHA-256)."""
    folder = resolve_data_dir(data_dir)
    result = {}
    for entry in SPONGE_FILES:
        path = folder / entry.file
        if not path.is_file():
            result[entry.name] = "missing"
        else:
            result[entry.name] = "ok" if sha256_file(path) == entry.sha256 else "mismatch"
    return result


if __name__ == "__main__":  # the command line lives in the CLI layer
    from cpp_rl.cli import data_main

    sys.exit(data_main())
