"""The reference-source role: what each drone's controller is asked to track, per control step.

The task calls every method below; a source overrides what it needs. A plain fixed reference
is :class:`FixedReference`; the team's leader-follower logic is
:class:`mjquad.team.leader_follower.LeaderFollower`.
"""

from __future__ import annotations

import abc

import numpy as np

from mjquad.state import Event, Reference, TeamState


class ReferenceSource(abc.ABC):
    """Role: per-drone references from the team state (and, for a team, the radio)."""

    def reset(self, rng: np.random.Generator, state: TeamState) -> None:
        """Starts an episode from ``state`` with the episode's generator."""
        return None

    @abc.abstractmethod
    def __call__(self, t_s: float, state: TeamState, active: np.ndarray) -> Reference:
        """The references at time ``t_s`` for the team in ``state``; ``active`` (N,) bool."""

    def sense(self, hits: list[np.ndarray]) -> None:
        """This step's obstacle-sensor hits of each drone, (k_i, 3) m."""
        return None

    @property
    def events(self) -> list[Event]:
        """Events the source produced (reconfigurations, losses, rescues), in time order."""
        return []

    def telemetry(self) -> dict[str, np.ndarray]:
        """Per-step values for the log: ``slot_W`` (N, 3) m and ``leader`` (index)."""
        return {}

    @property
    def status(self) -> str:
        """``"ok"``, or ``"blocked"`` once the mission cannot go on."""
        return "ok"

    @property
    def message(self) -> str:
        """Why the source is not ``ok`` (empty while it is)."""
        return ""

    @property
    def detours(self) -> list[dict]:
        """Avoidance manoeuvres planned so far (centre, radius, angles), for the Result."""
        return []


class FixedReference(ReferenceSource):
    """Holds one :class:`~mjquad.state.Reference` for every step (a step-response test).

    Args:
        reference: What every drone tracks, rows (N, ...).
    """

    def __init__(self, reference: Reference) -> None:
        self.reference = reference

    def __call__(self, t_s: float, state: TeamState, active: np.ndarray) -> Reference:
        return self.reference

    @classmethod
    def hold(cls, p_W: np.ndarray, yaw_rad: np.ndarray | None = None) -> FixedReference:
        """Hold positions ``p_W`` (N, 3) m at yaw ``yaw_rad`` (N,) rad (default 0)."""
        return cls(Reference.hold(p_W, yaw_rad))


class WrappedReference(ReferenceSource):
    """A reference source that delegates every role method to ``inner``; subclasses override
    what they observe or change (e.g. record the last references, or time the calls).

    Args:
        inner: The wrapped source.
    """

    def __init__(self, inner: ReferenceSource) -> None:
        self.inner = inner

    def reset(self, rng: np.random.Generator, state: TeamState) -> None:
        self.inner.reset(rng, state)

    def __call__(self, t_s: float, state: TeamState, active: np.ndarray) -> Reference:
        return self.inner(t_s, state, active)

    def sense(self, hits: list[np.ndarray]) -> None:
        self.inner.sense(hits)

    @property
    def events(self) -> list[Event]:
        return self.inner.events

    def telemetry(self) -> dict[str, np.ndarray]:
        return self.inner.telemetry()

    @property
    def status(self) -> str:
        return self.inner.status

    @property
    def message(self) -> str:
        return self.inner.message

    @property
    def detours(self) -> list[dict]:
        return self.inner.detours
