"""Files shipped with tjd: found inside the wheel or in a source checkout."""

from __future__ import annotations

from pathlib import Path

from .errors import TjdError

__all__ = ["config_path"]

_PACKAGE_DIR = Path(__file__).resolve().parent


def config_path(name: str) -> Path:
    """A file of ``configs/`` (``default.yaml``, ``paper-3dof.yaml``).

    The wheel carries them under ``tjd/_configs/`` (pyproject force-include);
    a source checkout has them in ``../configs/``.
    """
    for candidate in (_PACKAGE_DIR / "_configs" / name, _PACKAGE_DIR.parent / "configs" / name):
        if candidate.is_file():
            return candidate
    raise TjdError(
        f"shipped file {name!r} not found in {_PACKAGE_DIR / '_configs'} or {_PACKAGE_DIR.parent / 'configs'}"
    )
