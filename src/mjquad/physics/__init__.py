"""Physics: the vehicle model, rotors, aerodynamics, wind, mixer, arena, IMU and altimeter.

Imports nothing above it (only :mod:`mjquad.state` and :mod:`mjquad.resources`)."""
