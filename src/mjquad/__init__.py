"""mjquad: MuJoCo simulator for teams of cooperating OS4 quadrotors."""

__version__ = "0.1.0"
