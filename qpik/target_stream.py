"""Stamped target streams: from 10–100 Hz pose samples to a smooth 1 kHz target.

A policy or a teleop device produces poses at 10–100 Hz, each stamped with the time it was
produced (s, on the caller's clock). Held between samples that stream is a staircase; this
module turns it into the pose to aim at on every controller tick (:meth:`TargetStream.target`),
which :class:`qpik.stream.StreamingIK` then follows through its jerk-limited reference.

**Clock.** A sample stamped ``s`` that arrives at controller time ``a`` gives ``a − s`` =
clock offset + transport latency; the offset is estimated as the smallest ``a − s`` over the
last ``window`` samples (latency ≥ 0, the fastest arrival is the best estimate; the sliding
window follows slow drift). Stamp ``s`` therefore maps to controller time ``s + offset``.

**Rate.** The period T is the median stamp interval over the window, intervals of 1.5× the
lower quartile or more left out (dropped samples: not even a stream's first few intervals
are taken for its period when one of them is a drop).

**Delay.** Sample k is to be reached at controller time ``t_k = s_k + offset + D``, D = T +
a jitter margin: the path is followed delayed by one sample period, the earliest time at
which both ends of the interval being rendered are known — plus how much later than one
period after its predecessor a sample has actually arrived (uneven stamps, transport jitter,
the 1 ms tick that sees it), the 90th percentile over the window, so that jitter does not
make every other sample late. An even stream at a rate the tick divides has a margin of 0;
a dropped sample (a stamp interval of 1.5 periods or more) is not in the margin: it is
handled as late, below. The schedule
``offset + D`` follows the estimate by at most δ per sample, with 60·|v|·δ/T³ ≤ half of
``stop_jerk`` on every axis (v the output's velocity): moving a segment's end by δ moves
where it ends by v·δ, and at 100 Hz and 0.4 m/s one µs of that is already ~25 m/s³ of jerk.
At rest (a stream's start) the schedule is free. A sample that arrives much later than the margin
allows (less than half a period before its scheduled time) moves the schedule back: its
segment lasts the time the output needs to reach it at a steady change of speed,
2|Δx|/(|v₀| + |v_k|) (the output has kept moving on the stop segment meanwhile, so that is
less than the lateness), clipped to [T/2, 2T], so that the output never has to catch up
(which would take accelerations far above the path's). The schedule then returns towards
the estimate at the slew above: after a late outlier the delay is larger for a while.

**Interpolation: C² quintic segments, re-planned at every new sample.** When sample k
arrives (at ``now``), a quintic per axis runs from the current output state (x, ẋ, ẍ at
``now``) to (x_k, v_k, a_k) at ``t_k``; the axes are the position (m) and the rotation
vector (rad) relative to the current output orientation (re-anchored at every segment, so
rotations of any size are followed; the output's angular velocity and acceleration in the
new chart come from central differences of the old segment, h = 1 ms, error O(h²)). v_k, a_k
are the derivatives at s_k of the cubic through the last four samples (on the real, possibly
uneven stamps; fewer at a stream's start; an older sample less than ``KNOT_GAP`` periods
before the next knot is skipped, and stamp intervals under 1 ms are not periods), clipped to
``CAP_SLACK`` (2) × the caps ``velocity_cap`` / ``acceleration_cap`` (StreamingIK: its
reference's locked bounds, what the arm could follow at most); a segment starts from the
output's own velocity clipped likewise. Without those rules two samples 1 µs and 5 mm apart
gave a slope of km/s, and the output, re-planned from its own growing velocity at every
sample, ran 10⁵–10⁹ mm off the samples (random hostile streams, measured); a stream within
twice the caps is interpolated as before. A sample equal to the one before (the caller
stopped moving) ends at rest, v = a = 0: the polynomial would point backwards and ring.
(Per axis that rule would be wrong: two equal values of one axis are also a turning point
sampled symmetrically, where v = 0 puts a jerk spike into a 100 Hz stream.) Why this scheme:

* the output is C² by construction (every segment starts from the exact current state), so
  its jerk is bounded (a quintic's) and the reference follows it locked, without lag;
* it passes through every sample at the delay D; in between, its error against the path is
  that of the knot derivatives (O(T³·x⁗) for v, O(T²·x⁗) for a): 0.04 mm median at 10 Hz on
  the 0.4 m/s figure-eight of ``benchmarks/stamped_streams.py``, µm at 30 and 100 Hz. A
  quadratic over three samples was measured first: its acceleration error O(T·x''') doubled
  the figure-eight's peak acceleration at 10 Hz and made its jerk 10× the path's;
* it needs no future sample (a centred spline or a B-spline would need one more period of
  delay, a critically damped filter adds its own lag of 3/ω on top of the one period, and
  a filter fast enough for 1 mm amplifies the staircase's kinks past the jerk limit).

**No jerk bound of its own.** A segment's jerk is what its ends demand; under irregular
arrivals it can exceed what the arm follows, and then the reference shapes it (it is never
passed on raw). Stretching such segments in time was tried and dropped: every stretch moved
the schedule back, and the slew back is slow by design, so the delay ratcheted up.

**Late, missing, stopped.** If ``t_k`` passes with no newer sample (late, dropped, or the
stream stopped), the output starts a C² *stop segment* from its state at ``t_k`` — (x_k, v_k,
a_k) — to rest exactly on sample k (quintic, its duration the shortest from a ladder of
candidates for which the acceleration and jerk stay within ``stop_acceleration`` and
``stop_jerk`` per axis). A sample that arrives meanwhile re-plans from the current state, so a
late or dropped sample costs a brief slow-down, never a jump. After ``stale_timeout`` s
without a new sample the status is ``stale``: the output rests on the last sample, and the
next sample starts a new stream (offset and rate estimated afresh); its first sample is
reached by a stop segment from wherever the output is (the very first sample of all is aimed
at directly, as an unstamped target would be: the reference shapes that jump).

**What it cannot do** (physics, not a tuning choice): with one period of delay the output
reaches sample k at its velocity v_k at the very moment the next sample is due, so if the
stream dies *while moving*, stopping on sample k means braking past it and coming back: the
overshoot is that of the stop segment, ~0.1·v_k·τ_stop. Only more delay avoids it:
``lookahead`` (s, default 0) adds that much to the schedule and starts the stop segment as
soon as the next sample is overdue, ``lookahead`` before the output would reach the newest
one; if a stop within the stop bounds that never passes the newest sample exists in that
distance, it is the one taken (lookahead ≥ the braking time: no overshoot). The stop runs
straight (per axis) from where the output is to the newest sample, so a lookahead much
longer than the braking time cuts the path's corner, and on a curved path an axis can then
pass the sample again (FR3 figure-eight at 0.4 m/s, default reference limits: 74 mm past
it without lookahead, 0 with 0.3 or 0.5 s, 62 mm with 0.8 s). The same holds for a caller that stops abruptly (the same
pose repeated right after moving fast); a stream that slows to rest in its samples stops on
its last sample without overshoot. Apart from that brake the output never goes beyond the
newest sample: nothing is extrapolated.

**Jumps.** A sample the flange would have to reach from the one before faster than
``jump_speed`` (StreamingIK: the robot's Cartesian velocity limits) is not motion but a new
goal (a policy that changed its mind, a teleop device re-engaged elsewhere): the output rests
on it from its arrival, as on a stream's first sample, and the knots of the samples after it
start at it. The controller then sees its target jump (from a resting arm: a planned
joint-space move, :mod:`qpik.joint_move`). Interpolated instead, the jump sample got the
largest slope the caps allow, and the output ran past it: 0.1–0.4 m steps in random 10–100 Hz
streams took the arm a median 5–7 mm and at most 66 mm past the goal
(``benchmarks/path_file_steps.py``). Path files are read by the same rule
(:func:`qpik.paths.jump_intervals`).

**Sample bookkeeping.** A stamp equal to the newest one is the same sample handed in again
(callers at 1 kHz repeat it): ignored; with a *different* pose it is counted as a conflict
and dropped. An older stamp is out of order: dropped and counted. A stamp that maps to a
controller time more than ``stale_timeout`` after its own arrival is *ahead* (a clock glitch:
``arrival − stamp`` below the offset estimate by more than that): dropped and counted — taken
as a sample it would be reached at that time, and the segment from the moving output to it
would last that long, its quintic bulging metres away (v₀·τ) on the way; a caller's clock
that really jumped forward is followed once the stream has gone stale. A non-finite stamp or
an invalid pose is rejected and counted. Every such event is in the reason text of that call.
Once the stream is stale, any new sample (other than the newest handed in again) starts a new
stream, older stamp or not: a caller whose clock restarted is followed again after
``stale_timeout``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum

import numpy as np

from qpik.geometry import pose_problem, so3_exp, so3_log

#: default caller-settable stale timeout (s): no new sample for this long, the stream is stale
STALE_TIMEOUT = 0.2
#: samples over which offset and rate are estimated
WINDOW = 32
#: samples whose interpolating polynomial gives the velocity and acceleration at the newest one
KNOT_SAMPLES = 4
#: an older sample closer than this share of the period to the next knot is left out of the knots:
#: two samples 1 µs apart and 5 mm apart made the polynomial's slope 5 km/s (measured: the output
#: then went 10⁶ km off the path)
KNOT_GAP = 0.5
#: stamp intervals shorter than this (s) are not a stream's period (no caller streams above 1 kHz)
MIN_INTERVAL = 1e-3
#: a sample's velocity and acceleration are clipped to this many times the caps, and a segment
#: starts from the output's velocity clipped likewise: a stream within twice what the arm can do is
#: interpolated as if uncapped (a noisy or glitched stream: 5 mm of noise at 170 Hz made the
#: output, re-planned from its own growing velocity at every sample, run metres off the samples)
CAP_SLACK = 2.0
#: percentile of the samples' lateness (arrival after one period past the previous one) added to the delay
JITTER_PERCENTILE = 90.0
#: a stamp interval this many periods long or longer counts as a dropped sample, not as jitter
DROP_INTERVAL = 1.5
#: a sample that arrives less than this share of a period before its scheduled time moves the schedule
LATE_FRACTION = 0.5
#: share of stop_jerk that a change of the schedule (offset + delay) may add to a segment
SHIFT_JERK_SHARE = 0.5
#: the first sample of a stream is held from its arrival over this segment (s), at rest
MIN_SEGMENT = 2e-3
#: a stop segment younger than this share of the period is not reported as late (arrival jitter)
LATE_GRACE = 0.25
#: a tick this close to a segment's end (s) is at its end (sums of 1 ms steps are not exact)
END_TOLERANCE = 1e-9
#: central-difference step (s) for the output's angular motion when re-anchoring the rotation chart
CHART_STEP = 1e-3
#: stop-segment durations tried, shortest first (s)
STOP_DURATIONS = tuple(0.02 * 1.25**i for i in range(30))  # 20 ms … 13 s
_STOP_TAUS = np.array(STOP_DURATIONS)
_U = np.linspace(0.0, 1.0, 41)  # where a segment's acceleration and jerk are checked
_POS_BASIS = np.stack([_U**i for i in range(6)])  # u^i
_ACC_BASIS = np.stack([0 * _U, 0 * _U, 2 + 0 * _U, 6 * _U, 12 * _U**2, 20 * _U**3])  # d²/du² of u^i
_JERK_BASIS = np.stack([0 * _U, 0 * _U, 0 * _U, 6 + 0 * _U, 24 * _U, 60 * _U**2])  # d³/du³ of u^i


def _quantile(x: np.ndarray, q: float) -> float:
    """The q-quantile of x, linearly interpolated between order statistics (numpy's default
    percentile, without its overhead: this runs on the 1 ms tick)."""
    x = np.sort(x)
    h = (len(x) - 1) * q
    i = int(h)
    return float(x[i] if i + 1 >= len(x) else x[i] + (h - i) * (x[i + 1] - x[i]))


class StreamStatus(str, Enum):
    WAITING = "waiting"  # no sample yet
    FOLLOWING = "following"  # rendering the interpolation, the next sample not yet due
    LATE = "late"  # the newest sample's render time has passed without a newer one: stopping on it
    STALE = "stale"  # no new sample for stale_timeout: resting on the last sample


class SampleResult(str, Enum):
    NEW = "new"
    HELD = "held"  # the newest sample handed in again (same stamp, same pose)
    CONFLICT = "conflict"  # the newest stamp with a different pose: dropped
    OUT_OF_ORDER = "out_of_order"  # older than the newest: dropped
    AHEAD = "ahead"  # stamped more than stale_timeout ahead of the clock estimate: dropped
    REJECTED = "rejected"  # invalid pose or stamp


@dataclass
class StreamCounts:
    new: int = 0
    held: int = 0
    conflicts: int = 0
    out_of_order: int = 0
    ahead: int = 0
    rejected: int = 0
    wild: int = 0  # segments started from a velocity clipped to CAP_SLACK × velocity_cap
    stops: int = 0  # stop segments started: the render time passed the newest sample (late, dropped, stopped)
    jumps: int = 0  # samples further from the one before than jump_speed allows: aimed at directly
    streams: int = 0  # streams started (1 + restarts after going stale)


class _Segment:
    """Quintics x(u) = Σ c_i u^i, u = (t − t0)/τ ∈ [0, 1], for 6 axes (position, rotation vector
    relative to ``anchor``); held at u = 1 afterwards."""

    __slots__ = ("t0", "tau", "coeffs", "anchor")

    def __init__(self, t0: float, tau: float, coeffs: np.ndarray, anchor: np.ndarray):
        self.t0, self.tau, self.coeffs, self.anchor = t0, tau, coeffs, anchor

    @property
    def end(self) -> float:
        return self.t0 + self.tau

    def derivatives(self, t: float, clamp: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, ẋ, ẍ) (6,) at controller time t (s)."""
        u = (t - self.t0) / self.tau
        if clamp:
            u = min(max(u, 0.0), 1.0)
        c, tau = self.coeffs, self.tau
        p = np.array([1.0, u, u * u, u**3, u**4, u**5])
        dp = np.array([0.0, 1.0, 2 * u, 3 * u * u, 4 * u**3, 5 * u**4])
        ddp = np.array([0.0, 0.0, 2.0, 6 * u, 12 * u * u, 20 * u**3])
        return c @ p, c @ dp / tau, c @ ddp / tau**2

    def pose(self, t: float, clamp: bool = True) -> np.ndarray:
        u = (t - self.t0) / self.tau
        if clamp:
            u = min(max(u, 0.0), 1.0)
        x = self.coeffs @ np.array([1.0, u, u * u, u**3, u**4, u**5])
        out = np.eye(4)
        out[:3, 3] = x[:3]
        out[:3, :3] = so3_exp(x[3:]) @ self.anchor
        return out


#: the quintic's coefficients (of u⁰ … u⁵) from [x0, τ·v0, τ²·a0, x1, τ·v1, τ²·a1] (quintic Hermite basis)
_QUINTIC = np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 0.5, 0, 0, 0],
                     [-10, -6, -1.5, 10, -4, 0.5], [15, 8, 1.5, -15, 7, -1], [-6, -3, -0.5, 6, -3, 0.5]])


def quintic(x0, v0, a0, x1, v1, a1, tau: float) -> np.ndarray:
    """Coefficients (n, 6) in u = t/τ of the quintics with value, velocity and acceleration
    (x0, v0, a0) at u = 0 and (x1, v1, a1) at u = 1 (per-second derivatives, arrays (n,))."""
    ends = np.array([x0, v0, a0, x1, v1, a1], dtype=float) * _tau_powers(tau)
    return (_QUINTIC @ ends).T


def _tau_powers(tau: float) -> np.ndarray:
    """The column of powers of τ that quintic() scales its end conditions by."""
    return np.array([[1.0], [tau], [tau * tau], [1.0], [tau], [tau * tau]])


def knot_derivatives(stamps: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(v, a) at the last stamp of the polynomial through the last rows (stamps (m,), values
    (m, n), m ≤ KNOT_SAMPLES: degree m − 1, on the real stamps); 0, 0 if the last two rows are
    equal (the caller stopped: the polynomial would point backwards and ring)."""
    if np.array_equal(values[-1], values[-2]):
        return np.zeros(values.shape[1]), np.zeros(values.shape[1])
    h = stamps - stamps[-1]
    c = np.linalg.solve(np.vander(h, increasing=True), values)  # x(s_k + h) = Σ c_j h^j
    return c[1], (2 * c[2] if len(h) > 2 else np.zeros(values.shape[1]))


class TargetStream:
    """Stamped samples in, the pose to aim at on every tick out (module docstring).

    ``stale_timeout`` (s), ``stop_acceleration`` / ``stop_jerk`` (6,) per-axis bounds of the
    stop segment ([m, m, m, rad, rad, rad] per s², s³), ``window`` samples for the offset and
    rate estimates; ``velocity_cap`` / ``acceleration_cap`` (6,): per-axis caps on the velocity
    and acceleration the interpolation gives a sample (what the arm could do at most: a noisy
    or glitched stream's slopes are clipped to them); ``jump_speed = (v, ω)`` (m/s, rad/s; None:
    no jumps): a sample the flange would have to reach from the one before faster than that is a
    jump (module doc). All times are seconds; ``now`` is the controller's clock."""

    def __init__(self, stop_acceleration, stop_jerk, stale_timeout: float = STALE_TIMEOUT, window: int = WINDOW,
                 lookahead: float = 0.0, velocity_cap=math.inf, acceleration_cap=math.inf,
                 jump_speed: tuple[float, float] | None = None):
        self.stop_acceleration = np.broadcast_to(np.asarray(stop_acceleration, dtype=float), (6,)).copy()
        self.stop_jerk = np.broadcast_to(np.asarray(stop_jerk, dtype=float), (6,)).copy()
        self.velocity_cap = np.broadcast_to(np.asarray(velocity_cap, dtype=float), (6,)).copy()
        self.acceleration_cap = np.broadcast_to(np.asarray(acceleration_cap, dtype=float), (6,)).copy()
        if not (np.all(self.stop_acceleration > 0) and np.all(self.stop_jerk > 0)):
            raise ValueError("stop_acceleration and stop_jerk must be positive")
        if window < 3:
            raise ValueError(f"window must be at least 3 samples, got {window}")
        if not (math.isfinite(lookahead) and lookahead >= 0):
            raise ValueError(f"lookahead must be a non-negative number of seconds, got {lookahead!r}")
        self.lookahead = lookahead
        self.jump_speed = jump_speed
        self._piece = -math.inf  # stamp of the newest jump (relative to _stamp0): no knot before it
        self.stale_timeout = stale_timeout
        self.window = window
        self.counts = StreamCounts()
        self._stamps: deque[float] = deque(maxlen=window)  # stamps of the current stream (relative to _stamp0)
        self._poses: deque[np.ndarray] = deque(maxlen=window)
        self._lags: deque[float] = deque(maxlen=window)  # arrival − stamp
        self._stamp0 = None  # first stamp ever seen: stamps are kept relative to it (precision of time.time())
        self._segment: _Segment | None = None
        self._stopping = False  # the current segment is a stop segment onto the newest sample
        self._last_arrival = -math.inf
        self._shift: float | None = None  # offset + delay in use (s), slewed towards the estimate
        self._period: float | None = None

    # ------------------------------------------------------------------ estimates
    @property
    def period(self) -> float | None:
        """Median stamp interval (s) of the current stream, None before its second sample;
        intervals of DROP_INTERVAL × the lower quartile or more (dropped samples) left out.
        Computed once per new sample (the 1 ms tick reads it)."""
        return self._period

    def _estimate_period(self) -> float | None:
        if len(self._stamps) < 2:
            return None
        intervals = np.diff(np.asarray(self._stamps))
        intervals = intervals[intervals >= MIN_INTERVAL]
        if not intervals.size:
            return None
        return _quantile(intervals[intervals < DROP_INTERVAL * _quantile(intervals, 0.25)], 0.5)

    @property
    def delay(self) -> float | None:
        """The render delay D (s) in use: sample k is reached at its stamp + offset + D."""
        return None if self._shift is None else self._shift - min(self._lags)

    def _delay_estimate(self) -> float | None:
        """The period plus the jitter margin (module docstring), from the window."""
        period = self.period
        if period is None:
            return None
        lags, intervals = np.asarray(self._lags), np.diff(np.asarray(self._stamps))
        excess = (lags[1:] - lags.min()) + intervals - period  # how much later than one period after the previous
        excess = excess[intervals < DROP_INTERVAL * period]  # a dropped sample is handled as late, not waited for
        return period + (max(0.0, _quantile(excess, JITTER_PERCENTILE / 100)) if excess.size else 0.0)

    @property
    def offset(self) -> float | None:
        """Controller time minus caller time (s), estimated from arrivals; None before a sample."""
        return min(self._lags) - (self._stamp0 or 0.0) if self._lags else None

    def status(self, now: float) -> StreamStatus:
        if self._segment is None:
            return StreamStatus.WAITING
        if now - self._last_arrival > self.stale_timeout:
            return StreamStatus.STALE
        period = self.period
        if period is not None and self._stopping and now > self._segment.t0 + LATE_GRACE * period:
            return StreamStatus.LATE
        return StreamStatus.FOLLOWING

    def reason(self, now: float) -> str:
        """'' while following; otherwise what the stream is doing and why."""
        status = self.status(now)
        if status == StreamStatus.STALE:
            return (f"target stream stale (no new sample for {now - self._last_arrival:.3f} s > "
                    f"{self.stale_timeout:g} s); resting on the last sample")
        if status == StreamStatus.LATE:
            return "next stamped sample overdue; stopping smoothly on the last sample"
        if status == StreamStatus.WAITING:
            return "no stamped sample yet"
        return ""

    # ------------------------------------------------------------------ samples in
    def push(self, pose, stamp, now: float) -> SampleResult:
        """Hand in a sample (4×4 pose, stamp s on the caller's clock) at controller time ``now``."""
        try:
            stamp = float(stamp)
        except (TypeError, ValueError):
            stamp = math.nan
        if not math.isfinite(stamp) or pose_problem(pose) is not None:
            self.counts.rejected += 1
            return SampleResult.REJECTED
        if self._stamp0 is None:
            self._stamp0 = stamp
        s = stamp - self._stamp0
        pose = np.array(pose, dtype=float)
        if self._stamps and s == self._stamps[-1] and np.array_equal(pose, self._poses[-1]):
            self.counts.held += 1
            return SampleResult.HELD
        if self._segment is not None and self.status(now) == StreamStatus.STALE:  # a new stream
            self._stamps.clear(), self._poses.clear(), self._lags.clear()
            self._shift, self._piece = None, -math.inf
        if self._stamps:
            newest = self._stamps[-1]
            if s == newest:
                self.counts.conflicts += 1
                return SampleResult.CONFLICT
            if s < newest:
                self.counts.out_of_order += 1
                return SampleResult.OUT_OF_ORDER
            if now - s < min(self._lags) - self.stale_timeout:
                self.counts.ahead += 1
                return SampleResult.AHEAD
        self.counts.new += 1
        self._stamps.append(s)
        self._poses.append(pose)
        self._lags.append(now - s)
        self._last_arrival = now
        self._period = self._estimate_period()
        if len(self._stamps) > 1 and self._segment is not None and self._is_jump():
            self.counts.jumps += 1
            self._piece = s
            self._rest_on(pose, now)
        else:
            self._plan(now)
        return SampleResult.NEW

    def _is_jump(self) -> bool:
        """The newest sample is further from the one before than ``jump_speed`` covers in their
        stamp interval (:func:`qpik.paths.jump_intervals`, the rule path files are read by)."""
        if self.jump_speed is None:
            return False
        from qpik.paths import jump_intervals

        stamps = np.array([self._stamps[-2], self._stamps[-1]])
        return len(jump_intervals(stamps, np.array([self._poses[-2], self._poses[-1]]), self.jump_speed)) > 0

    def _rest_on(self, pose: np.ndarray, now: float) -> None:
        """The output rests on ``pose`` from ``now`` (the very first sample, or a jump: aimed at
        directly, the controller's reference shapes the jump)."""
        x = np.r_[pose[:3, 3], 0, 0, 0]
        self._segment = _Segment(now, MIN_SEGMENT, quintic(x, np.zeros(6), np.zeros(6), x, np.zeros(6), np.zeros(6),
                                                           MIN_SEGMENT), pose[:3, :3].copy())
        self._stopping = True

    def _plan(self, now: float) -> None:
        pose = self._poses[-1]
        if self._segment is None or len(self._stamps) < 2 or self.period is None:
            self.counts.streams += len(self._stamps) < 2
            self._stopping = True  # at rest on the sample until one that gives the stream a rate arrives
            if self._segment is None:  # the very first sample: aimed at directly (the reference shapes the jump)
                self._rest_on(pose, now)
                return
            # a stream resuming after going stale: a stop segment from the output's state onto its first sample
            x0, v0, a0, anchor = self._current_state(now)
            x1 = np.r_[pose[:3, 3], so3_log(pose[:3, :3] @ anchor.T)]
            tau = self._stop_duration(x1 - x0, v0, a0)
            self._segment = _Segment(now, tau, quintic(x0, v0, a0, x1, np.zeros(6), np.zeros(6), tau), anchor)
            return
        x0, v0, a0, anchor = self._current_state(now)
        knots = self._knots()
        stamps = np.asarray([self._stamps[i] for i in knots])
        values = np.array([np.r_[P[:3, 3], so3_log(P[:3, :3] @ anchor.T)] for P in (self._poses[i] for i in knots)])
        v1, a1 = knot_derivatives(stamps, values) if len(knots) > 1 else (np.zeros(6), np.zeros(6))
        v_cap, a_cap = CAP_SLACK * self.velocity_cap, CAP_SLACK * self.acceleration_cap
        v1, a1 = np.clip(v1, -v_cap, v_cap), np.clip(a1, -a_cap, a_cap)
        # controller time − stamp at which samples are reached
        shift = min(self._lags) + self._delay_estimate() + self.lookahead
        if self._shift is None:
            self._shift = shift
        else:  # slewed: moving the segment's end by δ moves it by v·δ: ≈ 60·v·δ/T³ of jerk
            with np.errstate(divide="ignore"):
                step = float(np.min(SHIFT_JERK_SHARE * self.stop_jerk * self.period**3 / (60.0 * np.abs(v0))))
            self._shift += min(max(shift - self._shift, -step), step)
        end = stamps[-1] + self._shift
        if end < now + LATE_FRACTION * self.period:  # much later than the margin allows: the schedule moves back
            end = now + self._natural_duration(values[-1] - x0, v0, v1)
            self._shift = end - stamps[-1]
        tau = end - now
        if np.any(np.abs(v0) > v_cap):  # far faster than the arm could follow: the output's state is not kept
            self.counts.wild += 1
            v0 = np.clip(v0, -v_cap, v_cap)
        self._segment = _Segment(now, tau, quintic(x0, v0, a0, values[-1], v1, a1, tau), anchor)
        self._stopping = False

    def _knots(self) -> list[int]:
        """Indices (oldest first) of the samples the newest one's derivatives are fitted through:
        the newest and up to KNOT_SAMPLES − 1 before it, each at least KNOT_GAP periods before
        the next knot (a near-duplicate stamp makes the polynomial's slope arbitrary), none
        before the newest jump (a different motion)."""
        gap = KNOT_GAP * (self.period or 0.0)
        knots = [len(self._stamps) - 1]
        for i in range(len(self._stamps) - 2, -1, -1):
            if len(knots) == KNOT_SAMPLES or self._stamps[i] < self._piece:
                break
            if self._stamps[knots[-1]] - self._stamps[i] >= gap:
                knots.append(i)
        return knots[::-1]

    def _natural_duration(self, dx: np.ndarray, v0: np.ndarray, v1: np.ndarray) -> float:
        """Time to cover dx starting at speed |v0| and arriving at |v1| at a steady change of
        speed, 2|dx|/(|v0| + |v1|) (translation; rotation if it does not move), within [T/2, 2T]."""
        period = self.period
        for axes in (slice(0, 3), slice(3, 6)):
            speed = np.linalg.norm(v0[axes]) + np.linalg.norm(v1[axes])
            if speed > 1e-6:
                return min(max(2.0 * float(np.linalg.norm(dx[axes])) / speed, 0.5 * period), 2.0 * period)
        return period

    def _current_state(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The output's (x, ẋ, ẍ) at ``now`` in a rotation chart anchored at its own orientation."""
        seg = self._advance(now)
        x, v, a = seg.derivatives(now)
        R = seg.pose(now)[:3, :3]
        if self._stopping and now >= seg.end:  # resting at the end of a stop segment: no motion
            before = after = np.zeros(3)
        else:  # the segment's own polynomial on both sides (beyond its ends too): its derivatives at now
            before, after = (so3_log(seg.pose(now + d, clamp=False)[:3, :3] @ R.T) for d in (-CHART_STEP, CHART_STEP))
        x = np.r_[x[:3], 0.0, 0.0, 0.0]
        v = np.r_[v[:3], (after - before) / (2 * CHART_STEP)]
        a = np.r_[a[:3], (after + before) / CHART_STEP**2]
        return x, v, a, R

    # ------------------------------------------------------------------ target out
    def _advance(self, now: float) -> _Segment:
        """The segment active at ``now``: once the next sample is overdue (``lookahead`` before
        the end of the segment to the newest one), the stop segment onto the newest sample,
        from the exact state of that moment."""
        seg = self._segment
        due = max(seg.t0, seg.end - self.lookahead)
        if not self._stopping and now > due + END_TOLERANCE:
            self.counts.stops += 1
            x, v, a = seg.derivatives(due)
            last = seg.derivatives(seg.end)[0]
            tau = self._stop_duration(last - x, v, a)
            self._segment = seg = _Segment(due, tau, quintic(x, v, a, last, np.zeros(6), np.zeros(6), tau),
                                           seg.anchor)
            self._stopping = True
        return seg

    def _stop_duration(self, dx: np.ndarray, v: np.ndarray, a: np.ndarray) -> float:
        """The shortest duration in STOP_DURATIONS whose stop quintic (from (0, v, a) to rest
        at dx) keeps |ẍ| ≤ max(stop_acceleration, |a|) and |x⃛| ≤ stop_jerk on every axis and,
        if one such duration allows it, never passes dx on an axis where dx ≠ 0 (no
        overshoot); if none keeps the bounds, the one closest to them."""
        tau = _STOP_TAUS[:, None]  # every candidate at once (one tick, not thirty)
        V, A = tau * v, tau**2 * a  # the quintic to rest at dx in u = t/τ (see quintic())
        c3, c4, c5 = 10 * dx - 6 * V - 1.5 * A, -15 * dx + 8 * V + 1.5 * A, 6 * dx - 3 * V - 0.5 * A
        c = np.stack([np.broadcast_to(A / 2, c3.shape), c3, c4, c5], axis=-1)  # u², u³, u⁴, u⁵ terms (n, 6, 4)
        acc = np.abs(c @ _ACC_BASIS[2:]).max(axis=-1) / tau**2
        jerk = np.abs(c @ _JERK_BASIS[2:]).max(axis=-1) / tau**3
        # the bound, or the acceleration it starts with if that is larger (a path faster than the bound)
        ratio = np.maximum(acc / np.maximum(self.stop_acceleration, np.abs(a)), jerk / self.stop_jerk).max(axis=1)
        ok = ratio <= 1.0 + 1e-9
        x = np.broadcast_to(V, c3.shape)[..., None] * _U + c @ _POS_BASIS[2:]  # (n, 6, points)
        side = np.sign(dx)[:, None]
        short = np.all(((x - dx[:, None]) * side <= 1e-12) | (side == 0), axis=(1, 2))  # never beyond dx
        if (ok & short).any():
            ok = ok & short
        return float(_STOP_TAUS[np.argmax(ok)] if ok.any() else _STOP_TAUS[np.argmin(ratio)])

    @property
    def started(self) -> bool:
        """Whether a sample has been accepted (there is a pose to aim at)."""
        return self._segment is not None

    def target(self, now: float) -> np.ndarray | None:
        """The pose (4×4) to aim at at controller time ``now``; None before the first sample."""
        if self._segment is None:
            return None
        return self._advance(now).pose(now)
