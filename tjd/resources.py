"""Files shipped with tjd (the schemas, the configs): the one place that finds them.

The wheel carries ``schemas/`` and two files of ``configs/`` under
``tjd/_schemas/`` and ``tjd/_configs/`` (pyproject ``force-include``); a
source checkout has them beside the package, in ``../schemas/`` and
``../configs/``.
"""

from __future__ import annotations

from pathlib import Path

from .errors import TjdError

__all__ = ["ShippedFileError", "config_path", "schema_file", "shipped_file"]

_PACKAGE_DIR = Path(__file__).resolve().parent
#: Folder of the source tree -> folder inside the wheel.
_WHEEL_FOLDERS = {"configs": "_configs", "schemas": "_schemas"}


class ShippedFileError(TjdError, LookupError):
    """A file that tjd ships is missing: a broken installation or checkout."""


def shipped_file(folder: str, name: str) -> Path:
    """The path of ``<folder>/<name>`` (``configs`` or ``schemas``): wheel first, then source."""
    candidates = (_PACKAGE_DIR / _WHEEL_FOLDERS[folder] / name, _PACKAGE_DIR.parent / folder / name)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise ShippedFileError(
        f"shipped file {folder}/{name} not found (looked for {candidates[0]} and {candidates[1]})"
    )


def config_path(name: str) -> Path:
    """A file of ``configs/`` (``default.yaml``, ``paper-3dof.yaml``)."""
    return shipped_file("configs", name)


def schema_file(name: str) -> Path:
    """The JSON Schema file of message kind ``name`` (``schemas/<name>.schema.json``)."""
    return shipped_file("schemas", f"{name}.schema.json")
