"""Files written whole or not at all: a temporary file beside the target, renamed
into place, so a run that stops half-way never leaves a half file among the results."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Callable


def write_atomic(path: Path, write: Callable[[str], None], suffix: str = ".tmp") -> None:
    """``write(tmp)`` writes the content to the temporary path ``tmp`` (ending in
    ``suffix``: some writers choose the format by it); then it replaces ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        os.chmod(tmp, 0o644)
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: Path, data: dict) -> None:
    def write(tmp: str) -> None:
        with open(tmp, "w") as fh:
            json.dump(data, fh, indent=2)
            fh.flush()
            os.fsync(fh.fileno())

    write_atomic(path, write)


def write_gif(path: Path, frames: list) -> None:
    """Every other frame, at 25 per second, looping."""
    import imageio.v2 as imageio

    write_atomic(path, lambda tmp: imageio.mimsave(tmp, frames[::2], duration=1 / 25, loop=0), suffix=".tmp.gif")
