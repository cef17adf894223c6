"""The error boundary of tsc's entry points (``tsc.train``, ``tsc.evaluate``,
``tsc.report``, ``tsc.play``).

A user error (a bad value, file or folder), a fault (a full disk, a read-only folder,
no memory) or Ctrl-C ends the command with one line on stderr and an exit status, never
a traceback: 2 for what the user can fix, 1 for other faults, 130 for Ctrl-C.
``HYDRA_FULL_ERROR=1`` (Hydra's own switch) shows the traceback instead, for debugging.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable

from hydra.errors import HydraException, OverrideParseException
from omegaconf.errors import OmegaConfBaseException

from tsc.checkpoint import CheckpointError
from tsc.core import AnswerError, ConfigError
from tsc.files import WHY, FileError
from tsc.scenarios import ScenarioError

USER_ERRORS = (ConfigError, ScenarioError, CheckpointError, AnswerError, FileError, HydraException,
               OmegaConfBaseException)
MAX_LINE = 2000  # characters of a message


def one_line(err: BaseException) -> str:
    """An error's message on one line: tsc's own where Hydra wraps it; Hydra's without
    its listing of the config search path."""
    while isinstance(err, HydraException) and isinstance(err.__cause__, USER_ERRORS):
        err = err.__cause__
    unknown = _unknown_field(err)
    if unknown:
        return unknown
    if isinstance(err, OverrideParseException):
        return (f"cannot read the override {err.override!r}: Hydra reads an unquoted value of letters, digits and "
                f"-_./: only; quote any other value (key='value')")
    lines = []
    for line in str(err).splitlines():
        if line.strip().startswith("Config search path"):
            break
        if line.strip():
            lines.append(line.strip())
    text = " ".join(lines) or type(err).__name__
    return text if len(text) <= MAX_LINE else f"{text[:MAX_LINE]}..."


def _unknown_field(err: BaseException) -> str | None:
    """tsc's message for a key that a plug-in's schema lacks (Hydra's "Key 'x' not in
    'EntropyConfig'"): the plug-ins that have it, or the closest field."""
    import dataclasses

    from omegaconf.errors import ConfigAttributeError, ConfigKeyError

    schema = getattr(err, "object_type", None)
    if not isinstance(err, (ConfigAttributeError, ConfigKeyError)) or not dataclasses.is_dataclass(schema):
        return None
    if not getattr(err, "full_key", None) or not str(err).startswith("Key '"):
        return None
    from tsc.experiment import unknown_field

    return unknown_field(str(err.full_key), schema)


def said(err: BaseException) -> str:
    """What went wrong, in one line."""
    if isinstance(err, MemoryError):
        return "out of memory: use fewer seeds (num_seeds), a smaller scenario or a smaller learner"
    if isinstance(err, OSError) and not isinstance(err, (FileError, *USER_ERRORS)) and err.errno in WHY:
        return f"{err.filename or 'a file'}: {WHY[err.errno]}"
    return one_line(err)


def exit_code(err: BaseException) -> int:
    if isinstance(err, KeyboardInterrupt):
        return 130
    return getattr(err, "exit_code", 2) if isinstance(err, USER_ERRORS) else 1


def run(prefix: str, body: Callable[[], int | None], errors: tuple[type[BaseException], ...] = ()) -> int:
    """``body()``'s exit status; an error of ``USER_ERRORS`` or ``errors``, an
    OSError, MemoryError or Ctrl-C as one line starting with ``prefix``, and its status."""
    debug = os.environ.get("HYDRA_FULL_ERROR") == "1"
    try:
        return body() or 0
    except KeyboardInterrupt as err:
        if debug:
            raise
        message, code = "interrupted (Ctrl-C)", exit_code(err)
    except (*USER_ERRORS, *errors, OSError, MemoryError) as err:
        if debug:
            raise
        message = said(err)
        code = 2 if isinstance(err, errors) else exit_code(err)
    print(f"{prefix} {message}", file=sys.stderr)
    return code


class Parser(argparse.ArgumentParser):
    """A bad argument is one line (the usage is what --help is for)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see --help)\n")
