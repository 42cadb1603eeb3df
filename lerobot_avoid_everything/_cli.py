"""How every command line of the project reports a user's mistake: one line on stderr, exit status 2, the flag
named, no traceback. A bug is not a user's mistake and keeps its traceback: only `USER_ERRORS` raised while the
settings are checked (before any planning, training or rollout) are turned into that line.

The library's own messages name settings as fields in backticks (`num_scenes`); a command line maps them to its
flags (`--num-scenes`) with `flag_names`.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Mapping
from typing import NoReturn

from lerobot_avoid_everything._resources import ResourceError

# What a wrong setting, path or input raises in this project, and what an expected fault does (a missing device,
# renderer or Hub, a folder another run holds): `ResourceError`.
USER_ERRORS = (
    ValueError,
    TypeError,
    KeyError,
    FileExistsError,
    FileNotFoundError,
    NotADirectoryError,
    IsADirectoryError,
    PermissionError,
    ResourceError,
)


def error_text(exc: BaseException) -> str:
    text = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)  # KeyError quotes its message
    return " ".join(str(text).split())  # one line


def fail(prog: str, message: str, status: int = 2) -> NoReturn:
    """One line on stderr and exit: 2 for a user's mistake, 1 for a fault after the work was done (a push)."""
    sys.stderr.write(f"{prog}: error: {' '.join(message.split())}\n")
    sys.exit(status)


def push_failed(prog: str, root, repo_id: str, exc: BaseException) -> NoReturn:
    """A push that failed after the dataset was written (the network, the Hub): one line, exit 1; nothing lost."""
    fail(
        prog,
        f"the dataset is written to {root}, but pushing it to {repo_id} failed"
        f" ({type(exc).__name__}: {error_text(exc)[:200]}); rerun the same command to push it",
        status=1,
    )


class ArgumentParser(argparse.ArgumentParser):
    """argparse, with its usage block left out of errors: one line naming the flag, exit 2."""

    def error(self, message: str) -> NoReturn:
        fail(self.prog, message)


def flag_names(message: str, parser: argparse.ArgumentParser | Mapping[str, str] | None = None) -> str:
    """`message` with each backticked field that is a flag of `parser` (or a key of the mapping) written as that
    flag: "`num_scenes` must be >= 1" -> "--num-scenes must be >= 1". With no parser (draccus, LeRobot's CLIs,
    whose flags are the field paths) every backticked field becomes `--<field>`."""
    if parser is None:
        return re.sub(r"`([A-Za-z_][\w.]*)`", r"--\1", message)
    if isinstance(parser, argparse.ArgumentParser):
        names = {  # a positional argument by its name in the usage line
            a.dest: max(a.option_strings, key=len) if a.option_strings else (a.metavar or a.dest)
            for a in parser._actions
            if a.dest != "help"
        }
    else:
        names = dict(parser)
    return re.sub(r"`([A-Za-z_][\w.]*)`", lambda m: names.get(m.group(1), m.group(0)), message)


def config_error_message(exc: BaseException) -> str:
    """The user's message inside a draccus parsing error: the setting's own ValueError from `__post_init__`, or
    the field and the value draccus could not decode."""
    from draccus.utils import DecodingError, DraccusException

    cause: BaseException | None = exc
    while isinstance(cause, DraccusException) and (cause.__cause__ or cause.__context__) is not None:
        if isinstance(cause, DecodingError):
            break
        cause = cause.__cause__ or cause.__context__
    if isinstance(cause, DecodingError):
        path = ".".join(cause.key_path)
        return f"--{path}: {' '.join(cause.message.split())}" if path else " ".join(cause.message.split())
    return flag_names(error_text(cause))


def parse_config(cls, args: list[str] | None, prog: str):
    """`draccus.parse(cls, args)`, a user's mistake reported on one line with exit 2 (`fail`)."""
    import draccus
    from draccus.utils import DraccusException

    try:
        return draccus.parse(cls, args=args)
    except DraccusException as exc:
        fail(prog, config_error_message(exc))
    except USER_ERRORS as exc:  # raised by a config's own checks, which draccus does not wrap
        fail(prog, flag_names(error_text(exc)))


def check_at_least(values: Mapping[str, float], least: float) -> None:
    """Each named value a real number >= `least` (NaN fails)."""
    for name, value in values.items():
        if not (isinstance(value, int | float) and not isinstance(value, bool) and value >= least):
            raise ValueError(f"`{name}` must be >= {least}, got {value!r}")


def check_positive_finite(values: Mapping[str, float]) -> None:
    for name, value in values.items():
        if not (isinstance(value, int | float) and not isinstance(value, bool) and 0 < value < math.inf):
            raise ValueError(f"`{name}` must be a positive finite number, got {value!r}")
