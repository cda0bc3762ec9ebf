"""The controllers by name: one registry read by the gain loader, the builder and the CLI."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from mjquad.control.backstepping import BacksteppingController, BacksteppingGains
from mjquad.control.base import Controller
from mjquad.control.pid import PIDController, PIDGains
from mjquad.physics.vehicle import VehicleParams


@dataclass(frozen=True)
class ControllerKind:
    """A controller law and its gains type.

    Attributes:
        make: Builds the controller from the vehicle parameters and one gain set, or one per
            drone (batched tuning).
        gains_type: The frozen dataclass its gain files load into.
    """

    make: Callable[[VehicleParams, Any], Controller]
    gains_type: type


#: Registry of controller names.
CONTROLLERS: dict[str, ControllerKind] = {
    "pid": ControllerKind(PIDController, PIDGains),
    "backstepping": ControllerKind(BacksteppingController, BacksteppingGains),
}


def make(name: str, params: VehicleParams, gains: Any | Sequence[Any]) -> Controller:
    """The controller ``name`` for ``params`` with ``gains`` (one set or one per drone).

    Raises:
        ValueError: for an unknown name (the message lists the known ones).
    """
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
    return CONTROLLERS[name].make(params, gains)
