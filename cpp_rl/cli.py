"""Command-line plumbing shared by the ``python -m cpp_rl.*`` entry points.

A user's mistake (unknown object, unknown key, bad value, missing file, a mesh that is not a disk)
ends the program with exit code 2 and one line on stderr that names the problem and the fix, with
no traceback. Hydra's own messages for composition errors span several lines, so the overrides
are composed once first with :func:`cpp_rl.config.compose`, which turns them into that one line.
"""

from __future__ import annotations

import functools
import logging
import sys
from typing import Any, Callable, Sequence

from cpp_rl.config import CONF_DIR, compose
from cpp_rl.errors import CppRLError

log = logging.getLogger(__name__)

EXIT_USER_ERROR = 2


def fail(message: str) -> None:
    """Print ``error: message`` as one line on stderr and exit with code 2."""
    sys.stderr.write("error: " + " ".join(str(message).split()) + "\n")
    sys.stderr.flush()
    raise SystemExit(EXIT_USER_ERROR)


def announcer(prefix: str) -> Callable[[str], None]:
    """A CLI's voice: ``announcer("cpp_rl.train")("...")`` prints ``[cpp_rl.train] ...`` as one
    line on stdout (what a user must see, e.g. where a run writes), flushed."""
    def say(line: str) -> None:
        sys.stdout.write(f"[{prefix}] {line}\n")
        sys.stdout.flush()

    return say


def precheck(config_name: str, overrides: list[str]) -> None:
    """Compose the config with ``overrides`` once (:func:`cpp_rl.config.compose`) and turn any
    error into :func:`fail`."""
    try:
        compose(overrides, config_name)
    except CppRLError as err:
        fail(str(err))


def hydra_entry(config_name: str) -> Callable[[Callable[[Any], Any]], Callable[[], None]]:
    """Decorate a task ``fn(cfg)`` into a ``main()`` that prechecks the overrides, runs the task
    under Hydra, and reports :class:`CppRLError` as one line."""
    import hydra

    def wrap(fn: Callable[[Any], Any]) -> Callable[[], None]:
        @functools.wraps(fn)
        def task(cfg: Any) -> Any:
            try:
                return fn(cfg)
            except CppRLError as err:
                fail(str(err))

        hydra_main = hydra.main(version_base=None, config_path=str(CONF_DIR),
                                config_name=config_name)(task)

        def main() -> None:
            args = sys.argv[1:]
            if not any(a.startswith("-") for a in args):  # plain overrides: check them first
                precheck(config_name, args)
            hydra_main()

        return main

    return wrap


def data_main(argv: Sequence[str] | None = None) -> int:
    """``python -m cpp_rl.data``: download, verify, path. Returns the exit code (2 on a user
    error or a failed verify).

    The progress bar is shown only when stderr is a terminal, so that on failure stderr holds
    just the one ``error: ...`` line.
    """
    import argparse

    from cpp_rl import data
    from cpp_rl.data import (DEFAULT_BASE_URL, download, get_entry, resolve_data_dir,
                             verify)

    parser = argparse.ArgumentParser(prog="python -m cpp_rl.data",
                                     description=data.__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log each file")
    sub = parser.add_subparsers(dest="command", required=True)
    p_dl = sub.add_parser("download", help="fetch the SPONGE meshes and verify their checksums")
    p_dl.add_argument("--dest", help="target folder (default: the resolved data dir)")
    p_dl.add_argument("--base-url", default=DEFAULT_BASE_URL, help="repository root URL")
    p_dl.add_argument("--force", action="store_true", help="download even if already present")
    p_dl.add_argument("--only", nargs="+", metavar="NAME",
                      help=f"subset of: {' '.join(f.name for f in data.SPONGE_FILES)}")
    p_ver = sub.add_parser("verify", help="check which files are present with the right checksum")
    p_ver.add_argument("--dir", help="data folder (default: the resolved data dir)")
    p_path = sub.add_parser("path", help="print the resolved data dir")
    p_path.add_argument("--dir", help="explicit data folder")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(message)s")
    try:
        if args.command == "download":
            paths = download(args.dest, args.base_url, args.only, args.force,
                             progress=sys.stderr.isatty())
            print(f"{len(paths)} file(s) ready in {resolve_data_dir(args.dest)}")
        elif args.command == "verify":
            status = verify(args.dir)
            for name, state in status.items():
                print(f"{name:8s} {get_entry(name).file:22s} {state}")
            if any(s != "ok" for s in status.values()):
                folder = resolve_data_dir(args.dir)
                raise CppRLError(f"some files in {folder} are missing or corrupt; run "
                                 f"`{data.download_command(folder)}`")
        else:
            print(resolve_data_dir(args.dir))
    except CppRLError as exc:
        sys.stderr.write("error: " + " ".join(str(exc).split()) + "\n")
        return EXIT_USER_ERROR
    return 0
