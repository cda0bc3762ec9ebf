"""The scenario rules that involve several keys (the schema loader checks each key alone).

:func:`rules` runs after :func:`mjquad.io.scenario.from_dict` has loaded every section; each
rule raises a :class:`~mjquad.io.schema.SchemaError` naming the first offending key.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from mjquad.io.schema import SchemaError

if TYPE_CHECKING:
    from mjquad.io.scenario import Scenario

#: Longest scenario, s (one day of simulated time).
MAX_DURATION_S = 86400.0
#: Shortest physics timestep, s (below it a run would never end).
MIN_TIMESTEP_S = 1e-6
#: The ``[wind]`` keys each kind reads (the others must keep their defaults).
WIND_KEYS = {"none": (), "constant": ("speed_mps", "direction"),
             "gusts": ("speed_mps", "direction", "period_s", "duration_s"),
             "turbulence": ("speed_mps", "direction", "intensity", "sigma_mps", "height_m")}


def rules(sc: Scenario, raw: dict[str, Any]) -> None:
    """The rules that involve several keys (the loader has checked each key on its own).

    Args:
        sc: The loaded scenario.
        raw: Its document (for values shown as written).

    Raises:
        SchemaError: naming the first key that breaks a rule.
    """
    for k, ob in enumerate(sc.obstacles):
        want = 3 if ob.shape == "box" else 2
        if len(ob.size_m) != want:
            raise SchemaError(f"obstacles[{k}].size_m", raw["obstacles"][k]["size_m"],
                              f"a {ob.shape} needs {want} sizes "
                              f"({'x, y, z extents' if want == 3 else 'radius, height'})")
    if sc.duration_s > MAX_DURATION_S:
        raise SchemaError("duration_s", raw.get("duration_s", sc.duration_s),
                          f"must be <= {MAX_DURATION_S:.0f} s (one day of simulated time)")
    ph = sc.physics
    if ph.record_rate_hz > 1.0 / ph.control_timestep_s * (1 + 1e-9):
        raise SchemaError("physics.record_rate_hz", ph.record_rate_hz, "must be <= the control "
                          f"rate 1 / physics.control_timestep_s = {1 / ph.control_timestep_s:g} Hz")
    if ph.timestep_s > 0.01:
        raise SchemaError("physics.timestep_s", ph.timestep_s,
                          "must be <= 0.01 s for the rotor dynamics")
    if ph.timestep_s < MIN_TIMESTEP_S:
        raise SchemaError("physics.timestep_s", ph.timestep_s,
                          f"must be >= {MIN_TIMESTEP_S:g} s")
    ratio = ph.control_timestep_s / ph.timestep_s
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise SchemaError("physics.control_timestep_s", ph.control_timestep_s,
                          f"must be an integer multiple of physics.timestep_s = {ph.timestep_s}")
    if ph.guidance_timestep_s:
        ratio = ph.guidance_timestep_s / ph.control_timestep_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise SchemaError("physics.guidance_timestep_s", ph.guidance_timestep_s,
                              "must be 0 or an integer multiple of physics.control_timestep_s = "
                              f"{ph.control_timestep_s}")
    if ph.control_timestep_s > sc.duration_s:
        raise SchemaError("physics.control_timestep_s", ph.control_timestep_s,
                          f"must not exceed duration_s = {sc.duration_s}")
    if ph.guidance_timestep_s > sc.duration_s:
        raise SchemaError("physics.guidance_timestep_s", ph.guidance_timestep_s,
                          f"must not exceed duration_s = {sc.duration_s}")
    t = sc.team
    if t.leader >= t.size:
        raise SchemaError("team.leader", t.leader, f"must be < team.size = {t.size}")
    if t.offsets_m and len(t.offsets_m) != t.size:
        raise SchemaError("team.offsets_m", [list(o) for o in t.offsets_m],
                          f"needs one offset per drone (team.size = {t.size})")
    if t.formation == "custom" and not t.offsets_m:
        raise SchemaError("team.formation", t.formation, "'custom' needs team.offsets_m")
    if t.formation != "custom" and t.offsets_m:
        raise SchemaError("team.offsets_m", [list(o) for o in t.offsets_m],
                          f"is only used with team.formation = 'custom' (not {t.formation!r})")
    if t.size > 1000:
        raise SchemaError("team.size", t.size, "must be <= 1000")
    for k, r in enumerate(sc.reconfigure):
        if r.formation == "custom":
            raise SchemaError(f"reconfigure[{k}].formation", r.formation,
                              "reconfiguring to 'custom' is not supported (give a named shape)")
        if r.at_s > sc.duration_s:
            raise SchemaError(f"reconfigure[{k}].at_s", r.at_s,
                              f"is after duration_s = {sc.duration_s}")
        if k and r.at_s < sc.reconfigure[k - 1].at_s:
            raise SchemaError(f"reconfigure[{k}].at_s", r.at_s,
                              f"is before reconfigure[{k - 1}].at_s = "
                              f"{sc.reconfigure[k - 1].at_s:g} (list the changes in time order)")
    for k, f in enumerate(sc.failures):
        if f.drone >= t.size:
            raise SchemaError(f"failures[{k}].drone", f.drone, f"must be < team.size = {t.size}")
        if f.at_s > sc.duration_s:
            raise SchemaError(f"failures[{k}].at_s", f.at_s,
                              f"is after duration_s = {sc.duration_s}")
        first = next(j for j, g in enumerate(sc.failures) if g.drone == f.drone)
        if first != k:
            raise SchemaError(f"failures[{k}].drone", f.drone,
                              f"already fails in failures[{first}] (at_s = "
                              f"{sc.failures[first].at_s:g})")
    for k, ob in enumerate(sc.obstacles):
        if ob.center_m[2] - (ob.size_m[2] if ob.shape == "box" else ob.size_m[1]) / 2 < -1e-9:
            raise SchemaError(f"obstacles[{k}].center_m", list(ob.center_m),
                              "puts the obstacle below the floor (z - height/2 < 0)")
    if sc.comms.loss >= 1:
        raise SchemaError("comms.loss", sc.comms.loss, "must be < 1 (a probability)")
    if sc.comms.timeout_s <= sc.comms.latency_s:
        raise SchemaError("comms.timeout_s", sc.comms.timeout_s,
                          f"must exceed comms.latency_s = {sc.comms.latency_s}")
    from mjquad.team import formation as fm

    if t.formation != "custom" and not fm.admits(t.formation, t.size):
        try:
            fm.slots(t.formation, t.size, 1.0)
        except fm.FormationError as e:
            raise SchemaError("team.formation", t.formation, str(e)) from None
    if t.size > 1:
        _spacing_rule(sc)
    _mission_end_rule(sc)
    if sc.mission.speed_mps >= sc.safety.max_speed_mps:
        raise SchemaError("mission.speed_mps", sc.mission.speed_mps,
                          f"must be below safety.max_speed_mps = {sc.safety.max_speed_mps} "
                          "(the followers need headroom to keep their slots)")
    if sc.wind.kind == "gusts" and sc.wind.duration_s > sc.wind.period_s:
        raise SchemaError("wind.duration_s", sc.wind.duration_s,
                          f"must not exceed wind.period_s = {sc.wind.period_s}")
    if sc.wind.kind == "gusts" and sc.wind.period_s < ph.control_timestep_s:
        raise SchemaError("wind.period_s", sc.wind.period_s, "must be at least "
                          f"physics.control_timestep_s = {ph.control_timestep_s:g} s")
    if sc.wind.kind == "gusts" and sc.wind.duration_s < ph.timestep_s:
        raise SchemaError("wind.duration_s", sc.wind.duration_s,
                          f"must be at least physics.timestep_s = {ph.timestep_s:g} s")
    if sc.wind.kind != "none" and sc.wind.speed_mps == 0:
        raise SchemaError("wind.speed_mps", sc.wind.speed_mps,
                          f"must be > 0 for wind.kind = {sc.wind.kind!r}")
    se, dt = sc.sensors, ph.control_timestep_s
    for name, steps in (("gnss_rate_hz", 1 / (se.gnss_rate_hz * dt) if se.gnss_rate_hz else 1),
                        ("gnss_latency_s", se.gnss_latency_s / dt)):
        if abs(steps - round(steps)) > 1e-6 or round(steps) < (name == "gnss_rate_hz"):
            raise SchemaError(f"sensors.{name}", getattr(se, name), "must give a whole number "
                              f"of control periods (physics.control_timestep_s = {dt:g} s)")


def file_rules(sc: Scenario, raw: dict[str, Any]) -> None:
    """The rules a scenario file must pass on top of :func:`rules` (checked by
    :func:`mjquad.io.scenario.load`, not by ``from_dict``: a program or a sweep may write
    documents that fly the runtime fallbacks, a shape the team cannot hold or a wind key
    another kind reads, on purpose).

    Raises:
        SchemaError: naming the first key that breaks a rule.
    """
    _reconfigure_rule(sc)
    _wind_keys_rule(sc, raw)
    departure_rule(sc, raw)


def departure_rule(sc: Scenario, raw: dict[str, Any]) -> None:
    """With ``mission.waypoints_m`` given, a ``mission.depart_s`` the document sets is before
    the end (a file's rule, and a sweep's overrides' too: a program may shorten a run on
    purpose; the default departure, 5 s, never trips it: a short run may just take off).

    Raises:
        SchemaError: naming ``mission.depart_s``.
    """
    mi = sc.mission
    given = isinstance(raw.get("mission"), dict) and "depart_s" in raw["mission"]
    if given and mi.waypoints_m and mi.depart_s >= sc.duration_s:
        raise SchemaError("mission.depart_s", mi.depart_s,
                          f"must be before duration_s = {sc.duration_s} (else the team never "
                          "leaves for mission.waypoints_m)")


def _wind_keys_rule(sc: Scenario, raw: dict[str, Any]) -> None:
    """A ``[wind]`` key set away from its default must be one that ``wind.kind`` reads (a
    ``speed_mps`` under the default kind ``none`` would otherwise fly in still air)."""
    import dataclasses

    used = WIND_KEYS.get(sc.wind.kind)
    if used is None:
        return
    written = raw.get("wind", {})
    for f in dataclasses.fields(sc.wind):
        if f.name == "kind" or f.name in used or f.name not in written:
            continue
        if getattr(sc.wind, f.name) != f.default:
            kinds = [k for k, names in WIND_KEYS.items() if f.name in names]
            raise SchemaError(f"wind.{f.name}", written[f.name],
                              f"is not used by wind.kind = {sc.wind.kind!r} (only by "
                              f"{' / '.join(map(repr, kinds))}); remove it or set wind.kind")


def _reconfigure_rule(sc: Scenario) -> None:
    """Each ``[[reconfigure]]`` shape can hold the team at that time: ``team.size`` less at
    most the drones whose failures come before it (the leader flies a fallback shape when
    members are lost, but a shape no count can fill is a mistake in the file)."""
    from mjquad.team import formation as fm

    for k, r in enumerate(sc.reconfigure):
        lost = len({f.drone for f in sc.failures if f.at_s <= r.at_s})
        sizes = range(max(1, sc.team.size - lost), sc.team.size + 1)
        if not any(fm.admits(r.formation, n) for n in sizes):
            counts = f"{sizes[0]}" if len(sizes) == 1 else f"{sizes[0]} to {sizes[-1]}"
            raise SchemaError(f"reconfigure[{k}].formation", r.formation,
                              f"cannot hold the team's {counts} drones at at_s = {r.at_s:g} "
                              f"(team.size = {sc.team.size})")


def _mission_end_rule(sc: Scenario) -> None:
    """The mission's last waypoint is not within an obstacle's clearance at the flight
    altitude (the leader could never reach it: the run would end ``blocked``). Only obstacles
    that span the flight altitude count, and the distance is horizontal, as the leader's ray
    fan and its block test see them (one below the flight level is flown over)."""
    if not sc.obstacles or not sc.mission.waypoints_m:
        return
    x, y = sc.mission.waypoints_m[-1]
    z = sc.mission.altitude_m
    margin = sc.safety.clearance_m + hull_radius_m()
    for k, ob in enumerate(sc.obstacles):
        cx, cy, cz = ob.center_m
        height = ob.size_m[2] if ob.shape == "box" else ob.size_m[1]
        if not cz - 0.5 * height <= z <= cz + 0.5 * height:
            continue
        if ob.shape == "box":
            dx, dy = (max(abs(a - c) - 0.5 * s, 0.0)
                      for a, c, s in zip((x, y), (cx, cy), ob.size_m[:2], strict=True))
            dist = math.hypot(dx, dy)
        else:
            dist = max(math.hypot(x - cx, y - cy) - ob.size_m[0], 0.0)
        if dist <= margin:
            raise SchemaError(f"mission.waypoints_m[{len(sc.mission.waypoints_m) - 1}]",
                              [x, y], f"the mission's end is {dist:.2f} m from obstacles[{k}] "
                              f"at mission.altitude_m = {z:g}, within safety.clearance_m + "
                              f"the hull radius = {margin:.2f} m: the leader cannot reach it")


def _spacing_rule(sc: Scenario) -> None:
    """Slots no closer than the smallest spacing the formation logic flies safely.

    That spacing is the closest two drones may come (``safety.min_separation_m``, or two
    hull radii if larger) plus the relative tracking allowance of
    :func:`mjquad.team.formation.min_spacing_m`; transitions keep the references that far
    apart, so the drones stay outside ``min_separation_m``.

    Raises:
        SchemaError: naming ``team.spacing_m`` or ``team.offsets_m`` and the smallest spacing.
    """
    from mjquad.team import formation as fm

    t, limit, speed = sc.team, sc.safety.min_separation_m, sc.mission.speed_mps
    age = sc.comms.latency_s + (sc.physics.guidance_timestep_s or sc.physics.control_timestep_s)
    hull = hull_radius_m()
    least = fm.min_spacing_m(max(limit, 2.0 * hull), age, speed)
    why = (f"the smallest spacing flown safely is {least:.2f} m (safety.min_separation_m = "
           f"{limit:g} m, or two hull radii = {2.0 * hull:.2f} m if larger, plus a "
           f"{fm.TRACKING_ALLOWANCE_M:g} m tracking allowance and {2 * age * speed:.2f} m for "
           f"the {age:g} s age of the leader's messages at mission.speed_mps = {speed:g})")
    if t.spacing_m < least - 1e-9:
        raise SchemaError("team.spacing_m", t.spacing_m, f"is too tight: {why}")
    if t.formation == "custom" and len(t.offsets_m) == t.size:
        import numpy as np

        closest = fm.min_distance(np.array(t.offsets_m, dtype=float))
        if closest < least - 1e-9:
            raise SchemaError("team.offsets_m", [list(o) for o in t.offsets_m],
                              f"puts two slots {closest:.2f} m apart: {why}")


def hull_radius_m() -> float:
    """Horizontal reach of the shipped vehicle's collision geoms about its CoM, m: each geom's
    bounding sphere (right for any attitude), read from the MJCF once."""
    global _HULL_RADIUS_M
    if _HULL_RADIUS_M is None:
        import mujoco

        from mjquad.resources import os4_model_path

        model = mujoco.MjModel.from_xml_path(str(os4_model_path()))
        _HULL_RADIUS_M = max((math.hypot(*model.geom_pos[g, :2]) + float(model.geom_rbound[g])
                              for g in range(model.ngeom)
                              if model.geom_contype[g] or model.geom_conaffinity[g]),
                             default=0.0)
    return _HULL_RADIUS_M


_HULL_RADIUS_M: float | None = None
