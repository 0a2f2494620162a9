"""Signal analysis of a run's columns: the flutter growth rate and period, the end of deployment, summaries.

Pure numpy on arrays (or on any mapping of columns such as `orchestrator.results.Results`): no files, no FMUs.

Summaries per run (`summarize`): peak |tip_deflection_z| and |tip_deflection_y| [m], the final spin rate
[rpm] when the structural FMU outputs one (the project FMU does not: then the final hub attitude angle
[deg]), the flutter growth rate [1/s] (`growth_rate`), wall time [s] and status.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

# Growth-rate estimator (see `growth_rate`):
MIN_ENVELOPE_PEAKS = 4        # fewer half-cycle peaks than this: no rate (NaN); 4 peaks = 1.5 periods
DEPLOYMENT_RATE_TOL = 1e-9    # m/s: |boom_length_rate| below this counts as "deployment stopped"
PEAK_FLOOR_REL = 1e-6         # peaks smaller than this fraction of the largest are noise, not the envelope
SPIN_COLUMNS = ("hub_spin_rate_rpm", "spin_rate_rpm", "hub_spin_rate")   # first present is reported [rpm]


class GrowthFit(NamedTuple):
    """Exponential envelope fit of an oscillation: rate [1/s], period [s], peaks used, fit window start [s]."""

    rate: float
    period: float
    peaks: int
    t_start: float


def _dominant_period(t: np.ndarray, x: np.ndarray) -> float:
    """Period [s] of the largest interior spectral peak of dx/dt (Hann window, zero padded).

    Differentiating weights the spectrum by frequency, which flattens the 1/f spectrum of a slow drift
    (a thermal step response); taking a local maximum (not the low-frequency edge) then ignores what is
    left of the drift.  The peak frequency is refined by a parabola through the three bins around it.
    """
    dt = t[1] - t[0]
    y = np.diff(x) / dt
    y = y - y.mean()
    n = len(y)
    nfft = 1 << int(math.ceil(math.log2(8 * n)))        # zero padding: fine frequency grid
    spec = np.abs(np.fft.rfft(y * np.hanning(n), nfft))
    df = 1.0 / (nfft * dt)
    lo = max(1, int(math.ceil(1.5 / (t[-1] - t[0]) / df)))   # at least 1.5 cycles in the window
    interior = np.nonzero((spec[1:-1] > spec[:-2]) & (spec[1:-1] >= spec[2:]))[0] + 1
    interior = interior[interior >= lo]
    if len(interior) == 0:
        return float("nan")
    k = int(interior[np.argmax(spec[interior])])
    a, b, c = spec[k - 1], spec[k], spec[k + 1]
    den = a - 2.0 * b + c
    shift = 0.5 * (a - c) / den if den < 0 else 0.0
    f = (k + shift) * df
    return 1.0 / f if f > 0 else float("nan")


def _half_cycle_peaks(tm: np.ndarray, osc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and values of max |osc| in each complete half cycle (between consecutive zero crossings), each
    refined by a parabola through log|osc| at the three samples around it (``dt`` = the grid step)."""
    sign = np.signbit(osc)
    cross = np.nonzero(sign[1:] != sign[:-1])[0] + 1       # first index of each new half cycle
    peaks_t, peaks_a = [], []
    for a, b in zip(cross[:-1], cross[1:]):              # complete half cycles only
        seg = np.abs(osc[a:b])
        if len(seg) == 0:
            continue
        i = a + int(np.argmax(seg))
        ti, ai = tm[i], abs(osc[i])
        if 0 < i < len(osc) - 1:                           # parabola through log|osc| at i-1, i, i+1
            y0, y1, y2 = (math.log(max(abs(osc[j]), 1e-300)) for j in (i - 1, i, i + 1))
            den = y0 - 2.0 * y1 + y2
            if den < 0:
                d = 0.5 * (y0 - y2) / den
                if abs(d) <= 1.0:
                    ti = tm[i] + d * dt
                    ai = math.exp(y1 - 0.25 * (y0 - y2) * d)
        peaks_t.append(ti)
        peaks_a.append(ai)
    return np.array(peaks_t), np.array(peaks_a)


def growth_rate(t, x, t_start: float = 0.0) -> GrowthFit:
    """Growth rate sigma [1/s] of the oscillation of ``x`` about its running mean, for t >= ``t_start``.

    Method: (1) resample x onto a uniform grid; (2) the dominant period P from the spectrum of the
    linearly detrended signal; (3) subtract the running mean over one period (a boxcar of P; only the part
    where the window fits is kept), which removes a slow drift such as the quasi-static thermal bending;
    (4) the envelope = the largest |oscillation| between consecutive zero crossings (half cycles), its time
    and value refined by a parabola through the three samples around it; (5) sigma = least-squares slope
    of log(envelope) against time.  Positive sigma: growing (flutter), negative: decaying.

    For a single mode x = m(t) + A exp(sigma t) sin(omega t + phi) the running mean is a linear
    time-invariant filter, which maps exp((sigma + i omega) t) to a multiple of itself: the residual keeps
    exactly sigma and omega, and the half-cycle maxima of |A exp(sigma t) sin(...)| lie on exp(sigma t)
    times a constant, so the fit is exact up to sampling and to the part of a slowly varying mean m that
    the twiced boxcar does not remove (its fourth derivative times O(P^4)).

    Parameters
    ----------
    t, x : array_like
        Times [s] (increasing) and signal (e.g. tip_deflection_z [m]).
    t_start : float
        Start of the fit window [s] (e.g. the time deployment stops).

    Returns
    -------
    GrowthFit
        ``rate`` is NaN when fewer than `MIN_ENVELOPE_PEAKS` half-cycle peaks are found.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    keep = (t >= t_start) & np.isfinite(x)
    t, x = t[keep], x[keep]
    nan = GrowthFit(float("nan"), float("nan"), 0, float(t_start))
    if len(t) < 8 or t[-1] <= t[0]:
        return nan
    dt = float(np.min(np.diff(t)))
    if dt <= 0:
        t, idx = np.unique(t, return_index=True)
        x = x[idx]
        dt = float(np.min(np.diff(t)))
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    xs = np.interp(grid, t, x)
    period = _dominant_period(grid, xs)
    if not math.isfinite(period):
        return nan
    h = max(1, int(round(period / dt / 2.0)))
    w = 2 * h + 1                                          # odd boxcar ~ one period, centred
    if 2 * w >= len(xs) - 4:
        return GrowthFit(float("nan"), period, 0, float(t[0]))
    box = np.ones(w) / w
    b1 = np.convolve(xs, box, mode="valid")              # B x, centred at index i + h
    b2 = np.convolve(b1, box, mode="valid")              # B B x, centred at index i + 2h
    mean = 2.0 * b1[h:h + len(b2)] - b2                  # twicing 2B - B^2: exact for cubic trends
    tm = grid[2 * h:2 * h + len(b2)]
    osc = xs[2 * h:2 * h + len(b2)] - mean
    peaks_t, peaks_a = _half_cycle_peaks(tm, osc, dt)
    if len(peaks_a):
        ok = peaks_a > PEAK_FLOOR_REL * peaks_a.max()
        peaks_t, peaks_a = peaks_t[ok], peaks_a[ok]
    if len(peaks_a) < MIN_ENVELOPE_PEAKS:
        return GrowthFit(float("nan"), period, len(peaks_a), float(t[0]))
    slope = np.polyfit(peaks_t, np.log(peaks_a), 1)[0]
    return GrowthFit(float(slope), float(period), int(len(peaks_a)), float(t[0]))


def deployment_stop_time(res) -> float:
    """The time [s] after which the boom length no longer changes (0 if it never does / no column)."""
    try:
        rate = np.asarray(res["boom_length_rate"], dtype=float)
    except KeyError:
        return 0.0
    moving = np.nonzero(np.abs(rate) > DEPLOYMENT_RATE_TOL)[0]
    t = np.asarray(res["time"], dtype=float)
    if len(moving) == 0:
        return float(t[0]) if len(t) else 0.0
    last = moving[-1]
    return float(t[min(last + 1, len(t) - 1)])


def _col(res, name):
    try:
        return np.asarray(res[name], dtype=float)
    except KeyError:
        return None


def summarize(res) -> dict[str, Any]:
    """Scalar summaries of one run (a `Results` or any mapping of columns with an ``info`` attribute).

    Returns
    -------
    dict
        ``peak_tip_z``, ``peak_tip_y`` [m] (max |.| over the run), ``final_spin_rate_rpm`` (NaN unless a
        column of `SPIN_COLUMNS` exists), ``final_hub_attitude_deg``, ``growth_rate`` [1/s],
        ``growth_period`` [s] and ``growth_peaks`` (`growth_rate` of tip_deflection_z after deployment
        stops), ``wall_time`` [s] (run.json total), ``status``.
    """
    nan = float("nan")
    out: dict[str, Any] = {}
    z, y = _col(res, "tip_deflection_z"), _col(res, "tip_deflection_y")
    out["peak_tip_z"] = float(np.max(np.abs(z))) if z is not None and len(z) else nan
    out["peak_tip_y"] = float(np.max(np.abs(y))) if y is not None and len(y) else nan
    spin = next((c for c in SPIN_COLUMNS if _col(res, c) is not None), None)
    out["final_spin_rate_rpm"] = float(_col(res, spin)[-1]) if spin and len(res["time"]) else nan
    att = _col(res, "hub_attitude_angle")
    out["final_hub_attitude_deg"] = float(att[-1]) if att is not None and len(att) else nan
    if z is not None and len(z):
        fit = growth_rate(res["time"], z, deployment_stop_time(res))
        out["growth_rate"], out["growth_period"], out["growth_peaks"] = fit.rate, fit.period, fit.peaks
    else:
        out["growth_rate"], out["growth_period"], out["growth_peaks"] = nan, nan, 0
    info = getattr(res, "info", {}) or {}
    out["wall_time"] = float(info.get("wall_time", {}).get("total", nan) or nan)
    out["status"] = info.get("status", "unknown")
    return out

