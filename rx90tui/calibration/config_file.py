"""Writing a calibration into the configuration file: one table replaced, the rest of the file
kept as written, the previous file kept as ``FILE.bak``, and nothing written that does not load
back as these very values."""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Sequence
from pathlib import Path

from rx90tui.config import load_config
from rx90tui.errors import ConfigError


# -- writing the result into the configuration file ----------------------------------------------
class CalibrationWriteError(Exception):
    """The configuration file was not changed (the reason says why)."""


def _calibration_header(site: str) -> re.Pattern[str]:
    return re.compile(rf"^\s*\[\s*teleop\s*\.\s*calibration\s*\.\s*{site}\s*\]\s*(#.*)?$")


def write_calibration(
    path: str | Path,
    site: str,
    xyz_m: Sequence[float],
    rpy_rad: Sequence[float],
    comment: str,
) -> Path:
    """Write ``[teleop.calibration.<site>]`` into the configuration file ``path``, keeping
    the rest of the file as it is; the previous file is kept as ``FILE.bak``. Returns it.

    The new text is first written beside the file and loaded as a configuration: only if it
    is valid and holds exactly these values does it replace the file. Raises
    :class:`CalibrationWriteError` (the file untouched) otherwise.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationWriteError(f"cannot read {path}: {exc.strerror or exc}") from None
    keys = [
        f"# {comment}\n",
        f"xyz_m = [{', '.join(repr(float(v)) for v in xyz_m)}]\n",
        f"rpy_rad = [{', '.join(repr(float(v)) for v in rpy_rad)}]\n",
    ]
    lines = text.splitlines(keepends=True)
    header = _calibration_header(site)
    at = next((i for i, line in enumerate(lines) if header.match(line)), None)
    if at is not None:
        end = next(
            (j for j in range(at + 1, len(lines)) if lines[j].lstrip().startswith("[")),
            len(lines),
        )
        kept = [
            line
            for line in lines[at + 1 : end]
            if not re.match(r"\s*(xyz_m|rpy_rad)\s*=", line)
            and not line.lstrip().startswith("# rx90tui calibrate")
        ]
        new_lines = lines[: at + 1] + keys + kept + lines[end:]
    else:
        if lines and not lines[-1].endswith("\n"):
            lines[-1] += "\n"
        new_lines = [*lines, "\n", f"[teleop.calibration.{site}]\n", *keys]
    new_text = "".join(new_lines)
    trial = path.with_name(path.name + ".calibrate-new")
    try:
        trial.write_text(new_text, encoding="utf-8")
        try:
            got = load_config(trial).teleop.calibration[site]
        except ConfigError as exc:
            raise CalibrationWriteError(
                f"{path}: the edited file would not be a valid configuration ({exc}); "
                f"add [teleop.calibration.{site}] by hand"
            ) from None
        if got.xyz_m != tuple(map(float, xyz_m)) or got.rpy_rad != tuple(map(float, rpy_rad)):
            raise CalibrationWriteError(
                f"{path}: [teleop.calibration.{site}] is written in a form this command does "
                "not edit (an inline table, dotted keys or a multi-line array): edit it by hand"
            )
        backup = path.with_name(path.name + ".bak")
        shutil.copy2(path, backup)
        os.replace(trial, path)
    except OSError as exc:
        raise CalibrationWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        trial.unlink(missing_ok=True)
    return backup


__all__ = ["CalibrationWriteError", "write_calibration"]
