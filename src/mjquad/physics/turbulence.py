"""Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797, low altitude) as one frozen field shared by
the team, sampled from an exact discretisation of the shaping filters.

**Spectra** (MIL-F-8785C §3.7.2; Ω spatial frequency, rad/m; one-sided, ∫₀^∞ Φ dΩ = σ²)::

    Φ_u(Ω) = σ_u² (2 L_u / π) / (1 + (L_u Ω)²)                       first order
    Φ_v(Ω) = σ_v² (L_v / π) (1 + 3 (L_v Ω)²) / (1 + (L_v Ω)²)²         second order
    Φ_w(Ω) = σ_w² (L_w / π) (1 + 3 (L_w Ω)²) / (1 + (L_w Ω)²)²         second order

with the spatial correlations R_u(r) = σ_u² e^(−r/L_u) and R_{v,w}(r) = σ² (1 − r / 2L) e^(−r/L).
MIL-HDBK-1797 writes the same spectra with half scale lengths (2 L_v, 2 L_w of the handbook are
the L_v, L_w here). **Low-altitude scales and intensities** (h < 1000 ft, h in ft, W20 the wind
speed at 20 ft / 6 m)::

    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2
    σ_w = 0.1 W20,  σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4

h is clamped to the handbook's 10..1000 ft (at 1000 ft the field is isotropic, L = h, σ_u = σ_w).
The handbook's levels take W20 = 15 / 30 / 45 kt for light / moderate / severe turbulence.

**Shaping filters.** In the distance ξ along the field (Laplace variable s, per metre) unit white
noise through G_u = σ_u √(2 L_u) / (1 + L_u s) and G_{v,w} = σ √L (1 + √3 L s) / (1 + L s)² has
exactly the spectra above (G_{v,w} in controllable canonical form, A = [[0, 1], [−1/L², −2/L]],
B = [0, 1]ᵀ, C = σ L^(−3/2) [1, √3 L]). They are discretised over the node spacing Δ exactly:
Φ = e^(AΔ) and the driving-noise covariance Q = ∫₀^Δ e^(Aτ) B Bᵀ e^(Aᵀτ) dτ from Van Loan's
block exponential, so the nodes are an exact sample of the stationary process (variance σ², no
Euler bias) for any Δ.

**One field for the team: Taylor's frozen-turbulence hypothesis.** The gusts form a frozen
pattern advected by the mean wind U e (speed U, unit direction e): the gust at world point p and
time t is g(ξ) with ξ = e·p − U t. The pattern is stored as filter states on nodes ξ_j = −j Δ,
generated lazily where a drone asks (upwind with Φ, downwind with the reverse-time model
Φ_b = P Φᵀ P⁻¹, Q_b = P − Φ_b P Φ_bᵀ, P the stationary covariance, each direction from its own
stream of the seeded generator, so the realisation does not depend on the order of the queries);
each drone reads the node nearest its ξ (resolution Δ, exact variance). Two drones a distance r
apart along the wind see gusts correlated by R(r) (the Dryden correlation), and drones at the same
along-wind coordinate see the same gusts. Cost per query is O(N) in the team size plus one node per
Δ of new air. Why this choice: the Dryden spectra are defined along a path through a frozen field,
so this reproduces them exactly in space, for every drone, with no interpolation; a grid of shared
filter states with interpolation would lower the variance between nodes and is not Dryden across
the grid. Limitation: the field is one-dimensional, so drones abreast (separated across the wind)
see identical gusts, where isotropic turbulence would decorrelate them as (1 − r/2L) e^(−r/L) —
for w with L_w = h that is 0.18 at r = h; so do drones stacked vertically (the scales are those
of one height), and motion across the wind does not change the gusts.

**Reference airspeed V.** The handbook's temporal spectrum is Φ(ω) = Φ(Ω = ω/V) / V for a path at
speed V through the field. Here V is not a parameter: each drone moves through the frozen pattern
at V_i = U − e·v_i, so a hovering drone sees the spectrum at V = U (the mean wind speed), one
flying into the wind at the team's speed s sees V = U + s, and one drifting with the wind sees
frozen gusts (where Taylor's hypothesis, valid for σ ≪ V, fails, as the handbook warns).

Node spacing: Δ = U × control step (a hovering drone meets one new node per control step, so its
gust sequence is exactly the discrete Dryden process at that step), kept in [L_min/1000, L_min/20].
"""

from __future__ import annotations

import math

import numpy as np
from scipy import linalg

from mjquad import validate
from mjquad.physics.wind import WindField, wind_velocity

FT_M = 0.3048  #: one foot, m
KT_MPS = 1852.0 / 3600.0  #: one knot, m/s
#: Wind speed at 20 ft (6 m) that sets each handbook turbulence level, m/s (15, 30, 45 kt).
W20_MPS = {"light": 15.0 * KT_MPS, "moderate": 30.0 * KT_MPS, "severe": 45.0 * KT_MPS}
#: Turbulence levels a scenario may name: "speed" takes W20 = the mean wind speed.
LEVELS = ("speed", *W20_MPS)
COMPONENTS = ("u", "v", "w")  #: along the horizontal mean wind, across it (to the left), up
_CHUNK = 256  # nodes generated at a time
_NONE = (2**62, -2**62)  # no query yet
_KEEP_L = 10.0  # nodes further than this many L_max from every recent query may be dropped


def low_altitude_scales(height_m: float, w20_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """MIL-F-8785C low-altitude intensities and scale lengths.

    Args:
        height_m: Height above ground, m (clamped to 10..1000 ft).
        w20_mps: Wind speed at 20 ft (6 m), m/s.

    Returns:
        (sigma_mps, L_m): intensities σ_u, σ_v, σ_w (m/s) and scale lengths L_u, L_v, L_w (m).
    """
    h_ft = min(max(height_m / FT_M, 10.0), 1000.0)
    s = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * w20_mps
    sigma = np.array([sigma_w / s**0.4, sigma_w / s**0.4, sigma_w])
    L_m = np.array([h_ft / s**1.2, h_ft / s**1.2, h_ft]) * FT_M
    return sigma, L_m


def dryden_psd(component: str, omega_radpm: np.ndarray, sigma_mps: float, L_m: float
               ) -> np.ndarray:
    """One-sided spatial Dryden spectrum Φ(Ω), (m/s)² per rad/m (∫₀^∞ Φ dΩ = σ²)."""
    x2 = (L_m * np.asarray(omega_radpm, dtype=float)) ** 2
    if component == "u":
        return sigma_mps**2 * 2.0 * L_m / math.pi / (1.0 + x2)
    return sigma_mps**2 * L_m / math.pi * (1.0 + 3.0 * x2) / (1.0 + x2) ** 2


def dryden_correlation(component: str, r_m: np.ndarray, sigma_mps: float, L_m: float
                       ) -> np.ndarray:
    """Dryden spatial correlation R(r) = E[g(ξ) g(ξ + r)], (m/s)²."""
    x = np.abs(np.asarray(r_m, dtype=float)) / L_m
    if component == "u":
        return sigma_mps**2 * np.exp(-x)
    return sigma_mps**2 * (1.0 - x / 2.0) * np.exp(-x)


def shaping_filter(component: str, sigma_mps: float, L_m: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State-space (A, B, C) of the component's shaping filter in distance (per metre), driven
    by unit white noise: dx = A x dξ + B dW, g = C x."""
    if component == "u":
        return (np.array([[-1.0 / L_m]]), np.array([[sigma_mps * math.sqrt(2.0 / L_m)]]),
                np.array([[1.0]]))
    A = np.array([[0.0, 1.0], [-1.0 / L_m**2, -2.0 / L_m]])
    B = np.array([[0.0], [1.0]])
    C = sigma_mps * L_m**-1.5 * np.array([[1.0, math.sqrt(3.0) * L_m]])
    return A, B, C


def discretise(A: np.ndarray, B: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of dx = A x dt + B dW over ``step`` (Van Loan, 1978).

    Returns:
        (Phi, Q): x_{k+1} = Phi x_k + w_k, w_k ~ N(0, Q).
    """
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, B @ B.T, A.T
    E = linalg.expm(M * step)
    Phi = E[n:, n:].T
    Q = Phi @ E[:n, n:]
    return Phi, (Q + Q.T) / 2.0


def _factor(Q: np.ndarray) -> np.ndarray:
    """S with S Sᵀ = Q for a symmetric positive semi-definite Q."""
    lam, V = np.linalg.eigh(Q)
    return V * np.sqrt(np.clip(lam, 0.0, None))


def _block_diag(mats: list[np.ndarray]) -> np.ndarray:
    return linalg.block_diag(*mats) if mats else np.zeros((0, 0))


class DrydenTurbulence(WindField):
    """Mean wind plus one frozen Dryden turbulence field shared by the team (module docstring).

    Attributes:
        mean_W: Mean wind, world frame, m/s.
        axes: Rows u (along the horizontal mean wind), v (across it), w (up), world frame.
        sigma_mps: Intensities σ_u, σ_v, σ_w, m/s.
        L_m: Scale lengths L_u, L_v, L_w, m.
        spacing_m: Node spacing Δ, m.
        A, B, C: Stacked shaping filters (5 states: u, v₁, v₂, w₁, w₂), per metre.
        Phi, Q: Exact transition and noise covariance over one node spacing.
        P: Stationary state covariance (C P Cᵀ = diag σ²).
    """

    def __init__(self, speed_mps: float, direction: tuple[float, float, float], *,
                 height_m: float, w20_mps: float | None = None,
                 sigma_mps: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 control_dt_s: float = 0.01) -> None:
        """Args:
            speed_mps: Mean wind speed U, m/s (> 0: it advects the field).
            direction: Direction the wind blows towards (world frame, not normalised).
            height_m: Height of the scales and intensities, m.
            w20_mps: Wind speed at 20 ft that sets the intensities, m/s (None: ``speed_mps``).
            sigma_mps: Intensities overriding the handbook's, m/s; 0 keeps the handbook's.
            control_dt_s: Control step, s (sets the node spacing).
        """
        if not speed_mps > 0:
            raise ValueError(f"turbulence needs a mean wind speed > 0, got {speed_mps!r}")
        wind_velocity(speed_mps, direction)  # (checks both)
        d = np.asarray(direction, dtype=float)
        self.e_W = d / np.linalg.norm(d)
        self.speed_mps = float(speed_mps)
        self.mean_W = self.speed_mps * self.e_W
        height_m = validate.number("turbulence height_m", height_m, lo=0.0)
        w20 = validate.number("turbulence w20_mps", speed_mps if w20_mps is None else w20_mps,
                              lo=0.0)
        control_dt_s = validate.number("turbulence control_dt_s", control_dt_s, above=0.0)
        sigma, self.L_m = low_altitude_scales(height_m, w20)
        over = validate.vector("turbulence sigma_mps", sigma_mps, 3)
        if np.any(over < 0):
            raise ValueError(f"turbulence sigma_mps must be >= 0 (0 keeps the handbook's), "
                             f"got {sigma_mps!r}")
        self.sigma_mps = np.where(over > 0, over, sigma)
        horiz = np.array([d[0], d[1], 0.0])
        u = (horiz / np.linalg.norm(horiz) if np.linalg.norm(horiz) > 1e-9
             else np.array([1.0, 0.0, 0.0]))
        self.axes = np.stack([u, np.cross([0.0, 0.0, 1.0], u), [0.0, 0.0, 1.0]])
        L_min = float(self.L_m.min())
        self.spacing_m = float(np.clip(self.speed_mps * control_dt_s, L_min / 1000.0,
                                       L_min / 20.0))
        abc = [shaping_filter(c, s, L) for c, s, L in zip(COMPONENTS, self.sigma_mps, self.L_m,
                                                          strict=True)]
        self.A, self.B, self.C = (_block_diag([m[k] for m in abc]) for k in range(3))
        self.Phi, self.Q = discretise(self.A, self.B, self.spacing_m)
        self.P = linalg.solve_continuous_lyapunov(self.A, -self.B @ self.B.T)
        self.Phi_back = self.P @ self.Phi.T @ np.linalg.inv(self.P)
        Q_back = self.P - self.Phi_back @ self.P @ self.Phi_back.T
        self._S_up, self._S_down = _factor(self.Q), _factor((Q_back + Q_back.T) / 2.0)
        self._keep = int(math.ceil(_KEEP_L * float(self.L_m.max()) / self.spacing_m))
        self._X = np.zeros((0, self.A.shape[0]))
        self._j_lo = 0
        self._recent = _NONE  # (lowest, highest) node queried since the last step
        self._rng_up = self._rng_down = None

    # ------------------------------------------------------------------------------ role

    def reset(self, rng: np.random.Generator, n: int) -> None:
        """Draws a new field: node 0 (ξ = 0) from the stationary distribution; the nodes up-
        and downwind of it come from two streams spawned from ``rng``."""
        self._rng_up, self._rng_down = rng.spawn(2)
        self._X = (_factor(self.P) @ rng.standard_normal(self.P.shape[0]))[None, :]
        self._j_lo = 0
        self._recent = _NONE

    def step(self, dt_s: float, v_W: np.ndarray) -> None:
        """The field is frozen: nothing advances; drops nodes far from every recent query."""
        lo, hi = self._recent
        if lo <= hi and len(self._X) > 4 * self._keep + 4 * _CHUNK:
            first = max(lo - self._keep - self._j_lo, 0)
            self._X = self._X[first:hi + self._keep - self._j_lo + 1].copy()
            self._j_lo += first
        self._recent = _NONE

    def __call__(self, t_s: float, p_W: np.ndarray) -> np.ndarray:
        return self.mean_W + self.gust(t_s, p_W) @ self.axes

    # ------------------------------------------------------------------------------ field

    @property
    def nodes_stored(self) -> int:
        """How many nodes of the pattern are held (bounded: far ones are dropped in step)."""
        return len(self._X)

    def frozen_coordinate(self, t_s: float, p_W: np.ndarray) -> np.ndarray:
        """ξ = e·p − U t of each point (N,), m: where in the advected pattern it sits."""
        return np.asarray(p_W, dtype=float) @ self.e_W - self.speed_mps * t_s

    def gust(self, t_s: float, p_W: np.ndarray) -> np.ndarray:
        """Turbulent components (u, v, w) at points ``p_W`` (N, 3) m, (N, 3) m/s."""
        if self._rng_up is None:
            raise RuntimeError("DrydenTurbulence.reset(rng, n) must be called first")
        xi_n = self.frozen_coordinate(t_s, p_W) * (-1.0 / self.spacing_m)
        j = np.floor(xi_n + 0.5).astype(np.int64)  # nearest node (halves upwind)
        if j.size:
            lo, hi = int(j.min()), int(j.max())
            if lo < self._j_lo or hi >= self._j_lo + len(self._X):
                self._cover(lo, hi)
            self._recent = (min(lo, self._recent[0]), max(hi, self._recent[1]))
        return self._X[j - self._j_lo] @ self.C.T

    def _cover(self, j_min: int, j_max: int) -> None:
        """Generates the nodes j_min..j_max that are missing (in chunks)."""
        j_hi = self._j_lo + len(self._X) - 1
        if j_max > j_hi:
            new = self._chain(self._X[-1], self.Phi, self._S_up, self._rng_up,
                              max(j_max - j_hi, _CHUNK))
            self._X = np.concatenate([self._X, new])
        if j_min < self._j_lo:
            m = max(self._j_lo - j_min, _CHUNK)
            new = self._chain(self._X[0], self.Phi_back, self._S_down, self._rng_down, m)
            self._X = np.concatenate([new[::-1], self._X])
            self._j_lo -= m

    @staticmethod
    def _chain(x: np.ndarray, Phi: np.ndarray, S: np.ndarray, rng: np.random.Generator,
               m: int) -> np.ndarray:
        """m states following ``x``: x_{k+1} = Phi x_k + S z_k."""
        w = rng.standard_normal((m, S.shape[1])) @ S.T
        out = np.empty((m, len(x)))
        for k in range(m):
            x = Phi @ x + w[k]
            out[k] = x
        return out
