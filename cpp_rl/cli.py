"""Command-line plumbing shared by the ``python -m cpp_rl.*`` entry points.

A user's mistake (unknown object, unknown key, bad value, missing file, a mesh that is not a disk)
ends the program with exit code 2 and one line on stderr that names the problem and the fix, with
no traceback. Hydra's own messages for composition errors span several lines, so the overrides
are composed once here first, and its exceptions are turned into that one line.
"""

from __future__ import annotations

import functools
import logging
import re
import sys
from typing import Any, Callable

from cpp_rl.config import CONF_DIR, known_objects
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


def explain_compose_error(err: BaseException, overrides: list[str]) -> str:
    """One line for a Hydra/OmegaConf composition error."""
    text = " ".join(str(err).split())
    cause = err.__cause__ or err.__context__
    cause_text = " ".join(str(cause).split()) if cause else ""
    m = re.search(r"Could not find '([\w/]+)/(\S+?)'", text)
    if m and m.group(1) == "object":
        return (f"unknown object '{m.group(2)}'; known objects: {', '.join(known_objects())} "
                f"(or object=mesh object.path=FILE for your own mesh)")
    if m:
        group = CONF_DIR / m.group(1)
        options = sorted(p.stem for p in group.glob("*.yaml")) if group.is_dir() else []
        return f"unknown {m.group(1)} '{m.group(2)}'; known: {', '.join(options) or 'none'}"
    both = text + " " + cause_text
    m = re.search(r"Key '([^']+)' (?:is )?not in (?:struct|'(\w+)')", both)
    if m:
        full = re.search(r"full_key: (\S+)", both)
        key = full.group(1) if full else m.group(1)
        return (f"unknown config key '{key}'; check its spelling "
                f"(list every key with: --cfg job)")
    m = re.search(r"Invalid value '([^']*)', expected one of \[([^\]]*)\]", both)
    if m:
        full = re.search(r"full_key: (\S+)", both)
        return (f"invalid value '{m.group(1)}' for {full.group(1) if full else 'a key'}; "
                f"use one of {m.group(2)}")
    m = re.search(r"Value '([^']*)' (?:of type '[^']*' )?could not be converted to (\w+)", both)
    if m:
        full = re.search(r"full_key: (\S+)", both)
        return (f"invalid value '{m.group(1)}' for {full.group(1) if full else 'a key'}; "
                f"it must be of type {m.group(2)}")
    first = (text.split(". ")[0] or cause_text)[:300]
    return f"invalid configuration: {first}; check the overrides {' '.join(overrides)}"


def precheck(config_name: str, overrides: list[str]) -> None:
    """Compose the config with ``overrides`` once and turn any error into :func:`fail`."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
            compose(config_name=config_name, overrides=overrides)
    except Exception as err:  # hydra and omegaconf raise many exception types
        fail(explain_compose_error(err, overrides))
    finally:
        GlobalHydra.instance().clear()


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
