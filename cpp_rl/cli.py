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
from typing import Any, Callable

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
