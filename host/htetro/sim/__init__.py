"""The digital twin: the firmware's own code against an emulated robot (private package).

``open_sim_port(**kw)`` returns a pyserial-like object that is the simulated robot's USB port; the
whole world (firmware, Roboclaw and encoder emulators, plant) runs behind it. Everything else in this
package is used by the ``htetro demo`` and ``htetro sim serve`` commands and by the tests.
"""

from __future__ import annotations

from typing import Any

__all__ = ["open_sim_port"]


def open_sim_port(**kw: Any) -> Any:
    """A pyserial-like port onto a fresh simulated robot. Keywords go to :class:`SimPort`."""
    from .port import SimSerialPort

    return SimSerialPort(**kw)
