"""Where installed files live: share/<package>/ under an ament prefix, the venv, or this checkout.

A native ROS install finds share directories through AMENT_PREFIX_PATH; the pip install puts them
under the venv prefix (sys.prefix) without setting it; a source checkout has them at the repo root.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from dsposer_ros.errors import DsposerError

PACKAGE = "dsposer_ros"
REPO_ROOT = Path(__file__).resolve().parent.parent


def _prefixes() -> list[Path]:
    env = os.environ.get("AMENT_PREFIX_PATH", "")
    prefixes = [Path(p) for p in env.split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return prefixes


def share_directory(package: str) -> Path | None:
    """share/<package> of the first prefix that has it, or None."""
    for prefix in _prefixes():
        candidate = prefix / "share" / package
        if candidate.is_dir():
            return candidate
    return None


def find_resource(relative: str, package: str = PACKAGE) -> Path:
    """A file or folder of this package (config/, bags/, models/, launch/), checkout first.

    The checkout wins so that a developer's edits are used without reinstalling.
    """
    in_checkout = REPO_ROOT / relative
    if (REPO_ROOT / "package.xml").is_file() and in_checkout.exists():
        return in_checkout
    share = share_directory(package)
    if share is not None and (share / relative).exists():
        return share / relative
    raise DsposerError(
        f"cannot find '{relative}' of {package}: looked in {REPO_ROOT} and share/{package} under "
        f"{', '.join(str(p) for p in _prefixes())}"
    )


def message_definition_dir(package: str) -> Path | None:
    """A message package's .msg folder: installed share/<pkg>/msg, else msg_defs/<pkg>/msg."""
    share = share_directory(package)
    if share is not None and (share / "msg").is_dir():
        return share / "msg"
    local = REPO_ROOT / "msg_defs" / package / "msg"
    return local if local.is_dir() else None
