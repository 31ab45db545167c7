"""Air data for the aircraft family: the ISA density, mean wind, Dryden turbulence, and an
aircraft's response to them (angle of attack, sideslip, crab, bank).

``aircraft_motion`` turns a planned air-relative velocity into the ground velocity and the
attitude of an aircraft flying it through a moving, turbulent air mass:

    vel_enu = vel_air + wind(h) + r,      r = LP(g) horizontally, HP(LP(g)) vertically
    v_s     = vel_air + LP_wc(r - g)
    C_nb    = [x_w y_w z_w] Rz(beta_0) Ry(-alpha_trim)

with g the Dryden gusts in ENU; LP the aircraft's translational response (three first-order
lags of RESPONSE_S / 3 each: it is carried by the air mass at low frequency and resists it at
high frequency); HP an altitude hold (a first-order high-pass of ALTITUDE_HOLD_S: the height
wanders by tens of metres instead of drifting with the integral of the vertical gusts);
r - g the gust the aircraft does not follow, which is airflow over it; LP_wc its weathercock
stability (three lags of WEATHERCOCK_S / 3 each: the nose turns into the relative wind below
about 2 rad/s); x_w = v_s / |v_s| the air velocity the attitude settles on; z_w the lift
direction, the specific force's component perpendicular to x_w; alpha_trim the angle of
attack that gives that lift and beta_0 a slow sideslip of imperfect coordination. The rest,
(r - g) - LP_wc(r - g), is faster than the aircraft turns: it changes the angle of attack and
sideslip the aircraft sees, not its attitude. A steady mean wind changes neither: the
aircraft flies its planned air velocity and crabs over the ground.

Frames: ENU navigation, FLU body (x forward, y left, z up). Euler angles are (roll, pitch,
yaw) of C_nb = Rz(yaw) Ry(pitch) Rx(roll) as in insbench.nav.rotation: a nose-up attitude
has negative pitch, a left (counter-clockwise) bank negative roll. Angle of attack and
sideslip take the usual signs: alpha > 0 when the air-relative velocity has a component
along -z_body (nose above it), beta > 0 when it has a component to the body's right (the air
meets the nose from the right).

scipy (a second to import) is imported by the functions that filter.
"""

import numpy as np

from ..validation import InputError, require_array, require_choice, require_count, require_range

G0 = 9.80665  # standard gravity, m/s^2 (the ISA's g0)
_FT = 0.3048  # m per ft
_KT = 1852.0 / 3600.0  # m/s per knot

# ISA troposphere (ISO 2533:1975; ICAO Doc 7488): sea-level density and temperature, lapse
# rate, specific gas constant of dry air. ISO 2533 tabulates from -2 km; the troposphere, and
# the linear temperature law below, end at 11 km.
_RHO0 = 1.225  # kg/m^3
_T0 = 288.15  # K
_LAPSE = 0.0065  # K/m
_R_AIR = 287.05287  # J/(kg K)
_ISA_HEIGHT_M = (-2000.0, 11000.0)

SEVERITIES = ("none", "light", "moderate", "severe")
# Wind speed at 20 ft of the low-altitude model, by severity (MIL-F-8785C Fig. 11): knots.
_W20_KT = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
# Medium/high-altitude turbulence intensity sigma, ft/s, against height, ft: MIL-F-8785C
# Fig. 7, the curves of probability of exceedance 1e-2 (light), 1e-3 (moderate) and 1e-5
# (severe), as JSBSim transcribes them (src/models/atmosphere/FGWinds.cpp, the POE table).
_POE_HEIGHT_FT = np.array(
    [
        500.0,
        1750.0,
        3750.0,
        7500.0,
        15000.0,
        25000.0,
        35000.0,
        45000.0,
        55000.0,
        65000.0,
        75000.0,
        80000.0,
    ]
)
_POE_SIGMA_FTPS = {
    "none": np.zeros(12),
    "light": np.array([6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0]),
    "moderate": np.array([8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0]),
    "severe": np.array([15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1]),
}
_LOW_FT, _HIGH_FT = 1000.0, 2000.0  # the low-altitude model below, the high one above
_HIGH_SCALE_FT = 1750.0  # MIL-F-8785C 3.7.2.1: L_u = L_v = L_w above 2000 ft (Dryden form)
_MIN_FT = 10.0  # the low-altitude laws are not used nearer the ground (MIL-F-8785C Fig. 10)

WIND_REFERENCE_M = 10.0  # height of the surface wind (WMO standard anemometer height)
WIND_SHEAR_EXPONENT = 1.0 / 7.0
WIND_SPEED_10M_MPS = (3.0, 12.0)  # per run
RESPONSE_S = 2.0  # time of the aircraft's response to gusts: its three lags add up to this
# The nose turns into the relative wind with a bandwidth (-3 dB) of 2 rad/s, of the order of
# the Dutch-roll and short-period frequencies.
WEATHERCOCK_S = 0.75
ALTITUDE_HOLD_S = 20.0  # time constant of the pilot's altitude hold against updrafts
CRUISE_ALPHA_RAD = np.deg2rad((2.0, 5.0))  # at the run's mean airspeed in level flight
LIFT_SLOPE_PER_RAD = (4.5, 5.5)
ZERO_LIFT_ALPHA_RAD = np.deg2rad((-3.0, -1.0))  # of the body x axis
SIDESLIP_SIGMA_RAD = np.deg2rad(0.5)
SIDESLIP_CORR_S = 5.0
MIN_AIRSPEED_MPS = 20.0
_BURN_IN_S = 5.0 * ALTITUDE_HOLD_S  # the slowest response filter's start decays by e^-5


def _require_heights(name, height, lo, hi):
    """height as a float array if every value lies in [lo, hi]."""
    h = np.asarray(height, dtype=float)
    for extreme in (np.min(h), np.max(h)):
        require_range(name, extreme, lo, hi)
    return h


def air_density(height_m):
    """Density of the ISA troposphere.

    Parameters
    ----------
    height_m : float or array
        Height above mean sea level, m, in [-2000, 11000], taken as geopotential height (the
        geometric height is 0.35 m more at 1500 m, 19 m more at 11 km).

    Returns
    -------
    float or array
        Density, kg/m^3, of the shape of height_m.
    """
    h = _require_heights("height_m", height_m, *_ISA_HEIGHT_M)
    temperature = _T0 - _LAPSE * h
    # ISO 2533 troposphere: hydrostatic balance with a linear temperature profile.
    return _RHO0 * (temperature / _T0) ** (G0 / (_R_AIR * _LAPSE) - 1.0)


def dryden_parameters(height_agl_m, severity):
    """Dryden turbulence intensities and scale lengths at a height (MIL-F-8785C 3.7).

    Below 1000 ft the low-altitude model, above 2000 ft the medium/high-altitude model (sigma
    from the probability-of-exceedance curves of MIL-F-8785C Fig. 7, interpolated linearly in
    height; the turbulence is isotropic there), and between them a linear interpolation from
    the low-altitude values at 1000 ft to the high-altitude values at 2000 ft.

    Parameters
    ----------
    height_agl_m : float
        Height above ground, m, in [0, 24384] (80000 ft, the top of MIL-F-8785C Fig. 7).
    severity : {'none', 'light', 'moderate', 'severe'}
        'light', 'moderate' and 'severe' are the probabilities of exceedance 1e-2, 1e-3 and
        1e-5 and the 20-ft winds 15, 30 and 45 kt; 'none' gives zero intensities.

    Returns
    -------
    sigma : (3,) array
        Intensities of the u, v, w gusts, m/s.
    length_m : (3,) array
        Scale lengths L_u, L_v, L_w, m.
    """
    require_choice("severity", severity, SEVERITIES)
    h_ft = require_range("height_agl_m", height_agl_m, 0.0, _POE_HEIGHT_FT[-1] * _FT) / _FT

    def low(h):
        h = max(h, _MIN_FT)
        shape = 0.177 + 0.000823 * h
        sigma_w = 0.1 * _W20_KT[severity] * _KT / _FT  # MIL-F-8785C Fig. 11
        sigma_uv = sigma_w / shape**0.4  # MIL-F-8785C Fig. 11
        length_uv = h / shape**1.2  # MIL-F-8785C Fig. 10
        return np.array([sigma_uv, sigma_uv, sigma_w]), np.array([length_uv, length_uv, h])

    def high(h):
        sigma = np.interp(h, _POE_HEIGHT_FT, _POE_SIGMA_FTPS[severity])
        return np.full(3, sigma), np.full(3, _HIGH_SCALE_FT)

    if h_ft <= _LOW_FT:
        sigma, length = low(h_ft)
    elif h_ft >= _HIGH_FT:
        sigma, length = high(h_ft)
    else:
        (sigma_lo, length_lo), (sigma_hi, length_hi) = low(_LOW_FT), high(_HIGH_FT)
        share = (h_ft - _LOW_FT) / (_HIGH_FT - _LOW_FT)
        sigma = sigma_lo + share * (sigma_hi - sigma_lo)
        length = length_lo + share * (length_hi - length_lo)
    return sigma * _FT, length * _FT


def _lag_cascade(n, dt, time_constant_s, order, gen):
    """States (n, order) of ``order`` first-order lags in cascade, z_1' = (w - z_1) / T and
    z_i' = (z_{i-1} - z_i) / T, driven by white noise w of one-sided PSD 1 (unit)^2 per rad/s,
    sampled every dt from the stationary state; and their stationary covariance (order, order).
    """
    from scipy.signal import lfilter
    from scipy.special import comb, factorial, gammainc

    h = dt / time_constant_s
    i, j = np.indices((order, order))
    # The noise reaches state i (counted from 0) through the impulse response
    # e^(-s/T) (s/T)^i / (i! T), and a one-sided PSD of 1 per rad/s is a two-sided spectral
    # density of pi, so the noise gathered over a time s has the covariance
    # (pi / T) C(i+j, i) 2^-(i+j+1) P(i+j+1, 2 s / T), P the regularised lower incomplete
    # gamma function: s = dt for the noise of one step, s -> inf for the stationary state.
    cov = np.pi / time_constant_s * comb(i + j, i) / 2.0 ** (i + j + 1)
    q_step = cov * gammainc(i + j + 1, 2.0 * h)
    # exp(A dt) of the cascade: e^-h h^(i-j) / (i-j)! on and below the diagonal.
    lag = np.maximum(i - j, 0)
    phi = np.where(i >= j, np.exp(-h) * h**lag / factorial(lag), 0.0)
    # q_step is nearly singular when dt << T (the later states gain little noise in a step),
    # so its square root comes from clipped eigenvalues rather than a Cholesky factor.
    lam, vec = np.linalg.eigh(q_step)
    lam0, vec0 = np.linalg.eigh(cov)
    x0 = vec0 @ (np.sqrt(np.clip(lam0, 0.0, None)) * gen.standard_normal(order))
    drive = gen.standard_normal((n - 1, order)) * np.sqrt(np.clip(lam, 0.0, None)) @ vec.T
    # phi is lower triangular with a constant diagonal, so each state is a first-order
    # recursion driven by its noise and the states before it: z[0] = x0, z[k+1] = phi z[k] + e.
    states = np.empty((n, order))
    for r in range(order):
        forced = drive[:, r] + states[:-1, :r] @ phi[r, :r]
        states[:, r] = lfilter([1.0], [1.0, -phi[r, r]], np.concatenate([[x0[r]], forced]))
    return states, cov


def dryden_gusts(n, rate_hz, airspeed_mps, sigma, length_m, gen):
    """Dryden turbulence: gust velocities along the air-path axes.

    The shaping filters of MIL-F-8785C 3.7 (Dryden form), with T_i = L_i / V,

        H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + T_u s)
        H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) T_v s) / (1 + T_v s)^2, H_w likewise,

    driven by white noise of one-sided PSD 1 per rad/s, so the gusts have the one-sided PSDs
    Phi_i(omega) = |H_i(j omega)|^2, (m/s)^2 per rad/s, and variances sigma_i^2. They are
    discretised exactly (the samples have the continuous process's autocovariance; their
    spectrum is its spectrum aliased at the Nyquist frequency) and start in the stationary
    state. The airspeed and the scale lengths are constant over the call: one run's mean
    airspeed, the turbulence at one height.

    Parameters
    ----------
    n : int
        Number of samples (>= 1).
    rate_hz : float
        Sample rate, Hz (> 0).
    airspeed_mps : float
        Airspeed V, m/s (> 0), the speed at which the aircraft crosses the frozen field.
    sigma : (3,) array
        Intensities of u, v, w, m/s (>= 0).
    length_m : (3,) array
        Scale lengths L_u, L_v, L_w, m (> 0).
    gen : numpy.random.Generator
        The turbulence's random stream (the caller owns it).

    Returns
    -------
    (n, 3) array
        u (longitudinal, along the air velocity), v (lateral, to the left), w (vertical, up),
        m/s.
    """
    n = require_count("n", n)
    dt = 1.0 / require_range("rate_hz", rate_hz, 0.0, np.inf, closed=False)
    speed = require_range("airspeed_mps", airspeed_mps, 0.0, np.inf, closed=False)
    sigma = require_array("sigma", sigma, (3,))
    length = require_array("length_m", length_m, (3,))
    if np.any(sigma < 0.0) or np.any(length <= 0.0):
        raise InputError(
            f"sigma = {sigma.tolist()!r}, length_m = {length.tolist()!r}: "
            "intensities must be >= 0 m/s and scale lengths > 0 m"
        )
    gusts = np.empty((n, 3))
    states, _ = _lag_cascade(n, dt, length[0] / speed, 1, gen)
    gusts[:, 0] = sigma[0] * np.sqrt(2.0 * length[0] / (np.pi * speed)) * states[:, 0]
    for i in (1, 2):
        states, _ = _lag_cascade(n, dt, length[i] / speed, 2, gen)
        # (1 + sqrt(3) T s) / (1 + T s)^2 = sqrt(3) / (1 + T s) + (1 - sqrt(3)) / (1 + T s)^2
        mix = np.array([np.sqrt(3.0), 1.0 - np.sqrt(3.0)])
        gusts[:, i] = sigma[i] * np.sqrt(length[i] / (np.pi * speed)) * (states @ mix)
    return gusts


def mean_wind_enu(height_agl_m, speed_10m_mps, direction_rad):
    """Mean wind, the air mass's velocity over the ground, growing with height.

    U(h) = U_10 (max(h, 10 m) / 10 m)^(1/7), the 1/7 power law of the wind profile over open
    terrain in neutral air (Peterson and Hennessey 1978, J. Appl. Meteorol. 17(3) 390),
    horizontal, of one direction at all heights. The law is fitted to the surface layer; above
    a few hundred metres it stands for the stronger winds aloft (6-25 m/s at 1500 m for
    U_10 in 3-12 m/s).

    Parameters
    ----------
    height_agl_m : (N,) array
        Height above ground, m.
    speed_10m_mps : float
        Wind speed 10 m above ground, m/s (>= 0).
    direction_rad : float
        Direction the wind blows TOWARD, rad, counter-clockwise from East (the ENU yaw
        convention: pi/2 is a wind blowing to the North, a southerly wind).

    Returns
    -------
    (N, 3) array
        Wind velocity, ENU, m/s.
    """
    h = require_array("height_agl_m", height_agl_m, (None,))
    speed10 = require_range("speed_10m_mps", speed_10m_mps, 0.0, np.inf)
    direction = require_range("direction_rad", direction_rad, -np.inf, np.inf, closed=False)
    ratio = np.maximum(h, WIND_REFERENCE_M) / WIND_REFERENCE_M
    speed = speed10 * ratio**WIND_SHEAR_EXPONENT
    return speed[:, None] * np.array([np.cos(direction), np.sin(direction), 0.0])


def _lags(x, dt, time_constant_s, count):
    """x (N, ...) through ``count`` first-order lags of time_constant_s each (poles matched,
    exp(-dt / T), unit gain at DC), along the first axis, from the steady state of x[0]."""
    from scipy.signal import lfilter, lfilter_zi

    pole = np.exp(-dt / time_constant_s)
    num, den = [(1.0 - pole) ** count], np.poly(np.full(count, pole))
    zi = lfilter_zi(num, den).reshape(-1, *([1] * (x.ndim - 1))) * x[:1]
    return lfilter(num, den, x, axis=0, zi=zi)[0]


def aircraft_motion(
    t,
    vel_air_enu,
    height_agl_m,
    gen_aircraft,
    gen_wind,
    gen_turbulence,
    severity="light",
    wind_speed_10m_mps=None,
    ground_height_m=0.0,
):
    """Ground velocity and attitude of an aircraft flying a planned air velocity through wind.

    Per run, from gen_aircraft: the lift-curve slope C_L_alpha, uniform in [4.5, 5.5] /rad;
    the zero-lift angle of attack of the body x axis alpha_0, uniform in [-3, -1] deg; the
    angle of attack in level flight at the run's mean airspeed V_m and the start height,
    uniform in [2, 5] deg, which sets the wing loading W/S = (alpha_cruise - alpha_0)
    C_L_alpha q(V_m, h_0); and a sideslip beta_0(t) of imperfect coordination, a third-order
    Gauss-Markov process (white noise through three lags of SIDESLIP_CORR_S / 3, smooth
    enough for continuous body rates) of standard deviation 0.5 deg. From gen_wind: the 10-m
    wind speed, uniform in [3, 12] m/s, and its direction, uniform; the mean wind grows with
    height (``mean_wind_enu``). From gen_turbulence: Dryden gusts (``dryden_gusts``) of the
    intensities and scale lengths at the start height, at V_m, both constant over the run.

    The ground velocity is the planned air velocity, plus the mean wind, plus the response r
    to the gust g (ENU): r = LP(g) horizontally, LP three first-order lags of RESPONSE_S / 3
    each, and HP(LP(g)) vertically, HP(s) = T s / (1 + T s) with T = ALTITUDE_HOLD_S the
    altitude hold. The attitude follows v_s = vel_air + LP_wc(r - g), the air-relative
    velocity through the weathercock response LP_wc (three lags of WEATHERCOCK_S / 3 each):
    the low-frequency horizontal gust leaves it at the plan (the aircraft drifts with the air
    mass at its planned airspeed and heading over the air), and in a slow updraft the altitude
    hold does not follow the aircraft descends through the air, nose down, at its trim angle of
    attack. Then x_w = v_s / V, V = |v_s|; the lift direction z_w is the specific force
    f = a - g_vec (a the ground acceleration, g_vec = (0, 0, -G0)) made perpendicular to x_w;
    the load factor n = |f_perp| / G0; and the body is the wind axes pitched nose-up by
    alpha_trim = alpha_0 + n (W/S) / (q C_L_alpha), q = rho(h) V^2 / 2, and yawed nose-left
    by beta_0. The angle of attack and sideslip returned are those of the air-relative
    velocity vel_enu - wind_enu in the body: the trim values plus the effect of the gust
    faster than LP_wc.

    Parameters
    ----------
    t : (N,) array
        Sample times, s, uniformly spaced (N >= 2).
    vel_air_enu : (N, 3) array
        Planned velocity relative to the air mass, ENU, m/s, twice continuously differentiable,
        its horizontal part >= 20 m/s throughout.
    height_agl_m : (N,) array
        Planned height above ground, m; sets the density, the mean wind and, at t[0], the
        turbulence.
    gen_aircraft, gen_wind, gen_turbulence : numpy.random.Generator
        The aircraft's, the wind's and the turbulence's random streams.
    severity : {'none', 'light', 'moderate', 'severe'}
        Turbulence (``dryden_parameters``).
    wind_speed_10m_mps : float or None
        None draws the 10-m wind speed; a number >= 0 replaces the draw (0.0: calm). The
        direction is drawn either way, so the other draws do not change.
    ground_height_m : float
        Height of the ground above mean sea level, m: the density is the ISA's at
        height_agl_m + ground_height_m.

    Returns
    -------
    vel_enu : (N, 3) array
        Ground velocity, ENU, m/s.
    euler : (N, 3) array
        (roll, pitch, yaw), rad, of C_nb = Rz(yaw) Ry(pitch) Rx(roll), FLU body.
    info : dict
        alpha_rad, beta_rad (N,): angle of attack and sideslip of the air-relative velocity;
        load_factor (N,); wind_enu (N, 3): mean wind plus gust, the air mass's velocity at
        the aircraft; gust_uvw (N, 3): the Dryden gusts, air-path axes; and the run's
        constants wing_loading_pa, lift_slope_per_rad, zero_lift_alpha_rad,
        wind_speed_10m_mps, wind_direction_rad (toward, counter-clockwise from East),
        turbulence_sigma_mps (3,), turbulence_length_m (3,), response_s, weathercock_s,
        altitude_hold_s.
    """
    t = require_array("t", t, (None,))
    n = t.shape[0]
    if n < 2 or not np.allclose(np.diff(t), t[1] - t[0], rtol=1e-9, atol=0.0) or t[1] <= t[0]:
        raise InputError(
            f"t: {n} sample times; at least 2 increasing, uniformly spaced times required"
        )
    dt = t[1] - t[0]
    vel_air = require_array("vel_air_enu", vel_air_enu, (n, 3))
    height = require_array("height_agl_m", height_agl_m, (n,))
    ground = require_range("ground_height_m", ground_height_m, *_ISA_HEIGHT_M)
    if wind_speed_10m_mps is not None:
        require_range("wind_speed_10m_mps", wind_speed_10m_mps, 0.0, np.inf)
    horizontal = np.hypot(vel_air[:, 0], vel_air[:, 1])
    slow = int(np.argmin(horizontal))
    if horizontal[slow] < MIN_AIRSPEED_MPS:
        raise InputError(
            f"vel_air_enu: horizontal airspeed {horizontal[slow]:.6g} m/s at "
            f"t = {t[slow]:.6g} s; aircraft_motion needs >= {MIN_AIRSPEED_MPS} "
            "m/s (the trim angle of attack grows as 1 / V^2)"
        )
    rho = air_density(height + ground)
    sigma, length = dryden_parameters(height[0], severity)

    cruise_alpha = gen_aircraft.uniform(*CRUISE_ALPHA_RAD)
    lift_slope = gen_aircraft.uniform(*LIFT_SLOPE_PER_RAD)
    alpha_0 = gen_aircraft.uniform(*ZERO_LIFT_ALPHA_RAD)
    states, cov = _lag_cascade(n, dt, SIDESLIP_CORR_S / 3.0, 3, gen_aircraft)
    sideslip = SIDESLIP_SIGMA_RAD * states[:, 2] / np.sqrt(cov[2, 2])
    mean_airspeed = float(np.mean(np.linalg.norm(vel_air, axis=1)))
    wing_loading = (cruise_alpha - alpha_0) * lift_slope * 0.5 * rho[0] * mean_airspeed**2

    speed10 = gen_wind.uniform(*WIND_SPEED_10M_MPS)
    direction = gen_wind.uniform(-np.pi, np.pi)
    if wind_speed_10m_mps is not None:
        speed10 = float(wind_speed_10m_mps)
    wind_mean = mean_wind_enu(height, speed10, direction)

    # The response filters start a burn-in earlier, on gusts met along the initial course.
    burn = int(np.ceil(_BURN_IN_S / dt))
    gust_all = dryden_gusts(n + burn, 1.0 / dt, mean_airspeed, sigma, length, gen_turbulence)
    # Low-altitude turbulence axes (MIL-F-8785C 3.7): u along the horizontal relative wind,
    # w vertical; the medium/high-altitude field is isotropic, so the same axes serve.
    axis_u = np.zeros((n, 3))
    axis_u[:, :2] = vel_air[:, :2] / horizontal[:, None]
    axis_v = np.stack([-axis_u[:, 1], axis_u[:, 0], np.zeros(n)], axis=1)
    axes = np.stack([axis_u, axis_v, np.broadcast_to([0.0, 0.0, 1.0], (n, 3))], axis=2)
    axes = np.concatenate([np.repeat(axes[:1], burn, axis=0), axes])
    gust_enu = np.einsum("kij,kj->ki", axes, gust_all)
    response = _lags(gust_enu, dt, RESPONSE_S / 3.0, 3)
    response[:, 2] -= _lags(response[:, 2], dt, ALTITUDE_HOLD_S, 1)
    settled = _lags(response - gust_enu, dt, WEATHERCOCK_S / 3.0, 3)
    gust_enu, response, settled = gust_enu[burn:], response[burn:], settled[burn:]

    vel_enu = vel_air + wind_mean + response
    vel_settled = vel_air + settled
    airspeed = np.linalg.norm(vel_settled, axis=1)
    x_w = vel_settled / airspeed[:, None]
    specific_force = np.gradient(vel_enu, dt, axis=0, edge_order=2) + np.array([0.0, 0.0, G0])
    lift = specific_force - np.sum(specific_force * x_w, axis=1, keepdims=True) * x_w
    load_factor = np.linalg.norm(lift, axis=1) / G0
    z_w = lift / (load_factor[:, None] * G0)
    y_w = np.cross(z_w, x_w)
    mat_nw = np.stack([x_w, y_w, z_w], axis=2)
    # Lift = weight times load factor, C_L = C_L_alpha (alpha - alpha_0).
    alpha_trim = alpha_0 + load_factor * wing_loading / (0.5 * rho * airspeed**2 * lift_slope)
    ca, sa = np.cos(alpha_trim), np.sin(alpha_trim)
    cb, sb = np.cos(sideslip), np.sin(sideslip)
    # C_wb = Rz(beta_0) Ry(-alpha_trim): the body x axis is (cos a cos b, cos a sin b, sin a)
    # in wind axes, above the air velocity by alpha and to its left by beta.
    mat_wb = np.stack(
        [
            np.stack([ca * cb, -sb, -sa * cb], axis=1),
            np.stack([ca * sb, cb, -sa * sb], axis=1),
            np.stack([sa, np.zeros(n), ca], axis=1),
        ],
        axis=1,
    )
    mat_nb = mat_nw @ mat_wb
    from ..nav.rotation import euler_from_mat_array

    euler = euler_from_mat_array(mat_nb)

    wind_enu = wind_mean + gust_enu
    vel_rel_body = np.einsum("kji,kj->ki", mat_nb, vel_enu - wind_enu)
    alpha = np.arctan2(-vel_rel_body[:, 2], vel_rel_body[:, 0])
    beta = np.arcsin(-vel_rel_body[:, 1] / np.linalg.norm(vel_rel_body, axis=1))
    info = {
        "alpha_rad": alpha,
        "beta_rad": beta,
        "load_factor": load_factor,
        "wind_enu": wind_enu,
        "gust_uvw": gust_all[burn:],
        "wing_loading_pa": wing_loading,
        "lift_slope_per_rad": lift_slope,
        "zero_lift_alpha_rad": alpha_0,
        "wind_speed_10m_mps": speed10,
        "wind_direction_rad": direction,
        "turbulence_sigma_mps": sigma,
        "turbulence_length_m": length,
        "response_s": RESPONSE_S,
        "weathercock_s": WEATHERCOCK_S,
        "altitude_hold_s": ALTITUDE_HOLD_S,
    }
    return vel_enu, euler, info
