"""htetro: host toolchain for the hTetro reconfigurable floor-cleaning robot.

Public API: :class:`htetro.Robot`, the :mod:`htetro.native` kinematics of the firmware core, and the
``htetro`` command line. Everything with a leading underscore is private.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"
__all__ = ["Robot", "__version__"]

if TYPE_CHECKING:
    from ._robot import Robot


def __getattr__(name: str) -> Any:
    # Imported lazily so `import htetro` stays cheap and works before the serial layer is needed.
    if name == "Robot":
        from ._robot import Robot

        return Robot
    raise AttributeError(f"module 'htetro' has no attribute {name!r}")
