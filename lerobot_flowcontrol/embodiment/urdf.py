"""Robot descriptions shipped by ``example-robot-data`` (a cmeel package with no Python module).

The URDFs live under ``<site-packages>/cmeel.prefix/share/example-robot-data/robots/<package>/``
and name their meshes with ``package://example-robot-data/robots/<package>`` paths; both MuJoCo and
Pinocchio get the text with those paths made absolute, so one file serves both.
"""

from __future__ import annotations

import functools
import site
import sys
from dataclasses import dataclass
from pathlib import Path

from lerobot_flowcontrol.core.errors import FlowControlError

SHARE = Path("cmeel.prefix") / "share" / "example-robot-data" / "robots"


class RobotDescriptionNotFoundError(FlowControlError, FileNotFoundError):
    pass


@dataclass(frozen=True)
class URDFDescription:
    """One URDF of example-robot-data: ``package`` (e.g. ``panda_description``) and its ``urdf`` path."""

    package: str
    urdf: str

    def text(self) -> str:
        """The URDF with its ``package://`` mesh paths made absolute."""
        return _urdf_text(self.package, self.urdf)


@functools.cache
def _package_dir(package: str, urdf: str) -> Path:
    candidates = [Path(p) for p in site.getsitepackages() + [site.getusersitepackages()]]
    candidates += [Path(p) for p in sys.path if p]
    for base in candidates:
        d = base / SHARE / package
        if (d / urdf).is_file():
            return d
    raise RobotDescriptionNotFoundError(
        f"example-robot-data's {package}/{urdf} was not found; install it with "
        "`pip install example-robot-data` (it ships under <site-packages>/cmeel.prefix/share)"
    )


@functools.cache
def _urdf_text(package: str, urdf: str) -> str:
    d = _package_dir(package, urdf)
    return (d / urdf).read_text().replace(f"package://example-robot-data/robots/{package}", str(d))
