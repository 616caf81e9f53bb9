"""The batch simulator's compiled servo kernel: every loop's hand and plant over a period.

:func:`advance` moves ``N`` closed loops through the servo ticks of one control
period, with the same rules as the single loop, called from the modules that own
them: the device force at each tick (:func:`~safeteleop.loop.device.segment_value`,
the output stage's rate limit and ramp), the hand
(:func:`~safeteleop.loop.operator.hand_step`) and the plant
(:func:`~safeteleop.loop.plants.integrate`). Each hand feels the device's output over
this period and reacts to what it felt ``τ`` earlier (zero before the start): the
output's segments are kept in a ring of ``H`` periods (arrays ``(H, N, m)`` and
``(H, N)``). Loops run in chunks, ticks
outside and loops inside, so the inner loop is vectorised across loops (its choices
are selects, not branches); in each chunk the loops whose forces are constant over
their segments (the usual case) take the plain held-force loop, the others the
shaped one.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from safeteleop.loop.device import limit_and_ramp, segment_value
from safeteleop.loop.operator import hand_step
from safeteleop.loop.plants import integrate

#: Loops per chunk of the servo kernel.
CHUNK = 256


# fmt: off
# Compiled kernels with many array arguments: their signatures and calls are kept
# compact, an argument list on a few lines, as the formatter would give one per line.
@njit(cache=True, error_model="numpy", inline="always")
def _constant(rate, gain, slope):  # pragma: no cover - compiled
    """Whether a device-output segment has one value from its first tick on (on or off)."""
    alpha, g = limit_and_ramp(1.0, rate, gain, slope)
    return (alpha == 1.0 and g == 1.0 and slope >= 0.0) or (g == 0.0 and slope <= 0.0)


@njit(cache=True, error_model="numpy")
def _hands(index, tick0, period_ticks, delay, stiffness, reaction, phi,
           gamma):  # pragma: no cover - compiled
    """Per-loop constants of loops ``index``: the delayed tick, its period switch, the hand."""
    first = tick0 - delay[index]
    switch = (first // period_ticks + 1) * period_ticks - first
    return (first, switch, stiffness[index], reaction[index], phi[index, 0, 0],
            phi[index, 0, 1], phi[index, 1, 0], phi[index, 1, 1], gamma[index, 0],
            gamma[index, 1])


@njit(cache=True, error_model="numpy", inline="always")
def _pushes(index, nudge, pushed):  # pragma: no cover - compiled
    """Which of loops ``index`` feel the push (1, else 0), and the push's last tick."""
    push = np.zeros(index.shape[0])
    last = 0
    if nudge is not None:  # (without a push this code is pruned when compiled)
        for i in range(index.shape[0]):
            push[i] = pushed[index[i]]
        last = nudge.shape[0] - 1
    return push, last


@njit(cache=True, error_model="numpy", inline="always")
def _load(index, a, P, V, U, D, Ddot, p, v, u, d, d_dot):  # pragma: no cover - compiled
    """Copy axis ``a`` of loops ``index``'s plants and hands into the working rows."""
    for i in range(index.shape[0]):
        n = index[i]
        p[i] = P[n, a]
        v[i] = V[n, a]
        u[i] = U[n, a]
        d[i] = D[n, a]
        d_dot[i] = Ddot[n, a]


@njit(cache=True, error_model="numpy", inline="always")
def _store(index, a, P, V, D, Ddot, p, v, d, d_dot):  # pragma: no cover - compiled
    """Write the working rows back to axis ``a`` of loops ``index``'s plants and hands."""
    for i in range(index.shape[0]):
        n = index[i]
        P[n, a] = p[i]
        V[n, a] = v[i]
        D[n, a] = d[i]
        Ddot[n, a] = d_dot[i]


@njit(cache=True, error_model="numpy", inline="always")
def _plan_segment(index, k, a, plan, low, rise):  # pragma: no cover - compiled
    """Load the end points of plan segment ``k`` on axis ``a`` for loops ``index``."""
    for i in range(index.shape[0]):
        n = index[i]
        low[i] = plan[n, k, a]
        rise[i] = plan[n, k + 1, a] - low[i]


@njit(cache=True, error_model="numpy", parallel=True)
def advance(tick0, h, P, V, U, D, Ddot, seg_start, seg_delta, seg_rate, seg_gain, seg_slope,
            period_ticks, phi, gamma, stiffness, reaction, delay, plan, limit, segment,
            easing, nudge, pushed):  # pragma: no cover - compiled
    """Advance every loop ``segment.size`` servo ticks from tick ``tick0`` (see the module).

    ``segment``/``easing`` are the plan segment and its smoothstep easing at each tick
    (:func:`~safeteleop.loop.operator.smoothstep_weights`), the same for every loop;
    ``nudge`` is a push on the stylus at every tick (:meth:`Nudge.ticks
    <safeteleop.loop.operator.Nudge.ticks>`, its last row zero), felt by the loops whose
    ``pushed`` is 1 (0: not).
    Each chunk's loops are split in two: those whose three device-output segments are
    all constant take the held-force loop, the others the shaped one.
    """
    N = P.shape[0]
    H = seg_start.shape[0]
    felt_slot = (tick0 // period_ticks) % H
    chunks = (N + CHUNK - 1) // CHUNK
    for c in prange(chunks):
        start = c * CHUNK
        stop = min(N, start + CHUNK)
        held = np.empty(stop - start, dtype=np.int64)
        shaped = np.empty(stop - start, dtype=np.int64)
        n_held = 0
        n_shaped = 0
        for n in range(start, stop):
            first = tick0 - delay[n]
            period = first // period_ticks
            settled = True
            for slot in (felt_slot, period % H, (period + 1) % H):
                if not _constant(seg_rate[slot, n], seg_gain[slot, n], seg_slope[slot, n]):
                    settled = False
            if settled:
                held[n_held] = n
                n_held += 1
            else:
                shaped[n_shaped] = n
                n_shaped += 1
        if n_held:
            _loops(held[:n_held], None, tick0, h, P, V, U, D, Ddot, seg_start, seg_delta,
                   seg_rate, seg_gain, seg_slope, period_ticks, phi, gamma, stiffness, reaction,
                   delay, plan, limit, segment, easing, felt_slot, nudge, pushed)
        if n_shaped:
            _loops(shaped[:n_shaped], True, tick0, h, P, V, U, D, Ddot, seg_start, seg_delta,
                   seg_rate, seg_gain, seg_slope, period_ticks, phi, gamma, stiffness, reaction,
                   delay, plan, limit, segment, easing, felt_slot, nudge, pushed)


@njit(cache=True, error_model="numpy", inline="always")
def _segment_shape(index, slots, seg_rate, seg_gain, seg_slope,
                   segment):  # pragma: no cover - compiled
    """Rows 2–4 of ``segment`` (5, size): rate, gain and slope of each loop's segment ``slots``."""
    for i in range(index.shape[0]):
        n = index[i]
        segment[2, i] = seg_rate[slots[i], n]
        segment[3, i] = seg_gain[slots[i], n]
        segment[4, i] = seg_slope[slots[i], n]


@njit(cache=True, error_model="numpy", inline="always")
def _segment_ends(index, slots, a, seg_start, seg_delta, segment):  # pragma: no cover - compiled
    """Rows 0–1 of ``segment`` (5, size): axis ``a``'s start and change of segment ``slots``."""
    for i in range(index.shape[0]):
        n = index[i]
        segment[0, i] = seg_start[slots[i], n, a]
        segment[1, i] = seg_delta[slots[i], n, a]


@njit(cache=True, error_model="numpy", inline="always")
def _segment_at(segment, i, clock):  # pragma: no cover - compiled
    """Loop ``i``'s value of a loaded ``segment`` (5, size) at tick ``clock``, N."""
    return segment_value(segment[0, i], segment[1, i], clock, segment[2, i], segment[3, i],
                         segment[4, i])


@njit(cache=True, error_model="numpy", inline="always")
def _shaped_forces(i, j, clock, offset, switch, first, b_valid, felt_segment, before_segment,
                   after_segment):  # pragma: no cover - compiled
    """Loop ``i``'s felt and delayed device force at tick ``j`` of a shaped period, N."""
    felt = _segment_at(felt_segment, i, clock)
    # Both reaction spans' values, then a select: the loop vectorises.
    early = j < switch[i]
    past = offset[i] + clock if early else clock - switch[i]
    span_before = _segment_at(before_segment, i, past)
    span_after = _segment_at(after_segment, i, past)
    valid = b_valid[i]
    delayed = (span_before if valid else 0.0) if early else (
        span_after if first[i] + j >= 0 else 0.0)
    return felt, delayed


@njit(cache=True, error_model="numpy")
def _loops(index, shaped, tick0, h, P, V, U, D, Ddot, seg_start, seg_delta, seg_rate, seg_gain,
           seg_slope, period_ticks, phi, gamma, stiffness, reaction, delay, plan, limit, segment,
           easing, felt_slot, nudge, pushed):  # pragma: no cover - compiled
    """Loops ``index``: held (``shaped`` None) or shaped (``shaped`` True).

    Held loops' device forces are constant over their segments; a shaped loop's force is
    still moving (rate limit or ramp at work). Like a push (``nudge``), the choice is made
    when compiled (a branch on None is pruned), so each inner loop has no branch.
    """
    m = P.shape[1]
    H = seg_start.shape[0]
    size = index.shape[0]
    first, switch, stiff, react, f00, f01, f10, f11, g0, g1 = _hands(
        index, tick0, period_ticks, delay, stiffness, reaction, phi, gamma)
    push, last = _pushes(index, nudge, pushed)
    p = np.empty(size)
    v = np.empty(size)
    u = np.empty(size)
    d = np.empty(size)
    d_dot = np.empty(size)
    low = np.empty(size)
    rise = np.empty(size)
    if shaped is None:
        before = np.empty(size)
        after = np.empty(size)
        felt = np.empty(size)
    else:
        offset = np.empty(size)
        b_valid = np.empty(size, dtype=np.bool_)
        b_slot = np.empty(size, dtype=np.int64)
        a_slot = np.empty(size, dtype=np.int64)
        for i in range(size):
            period = first[i] // period_ticks
            offset[i] = first[i] - period * period_ticks
            b_valid[i] = first[i] >= 0
            b_slot[i] = period % H
            a_slot[i] = (period + 1) % H
        # The three device-output segments a loop reads, each as rows (start, delta, rate,
        # gain, slope): this period's (felt) and the two of its delayed reaction spans
        # (before / after the switch).
        f_slot = np.full(size, felt_slot, dtype=np.int64)
        felt_segment = np.empty((5, size))
        before_segment = np.empty((5, size))
        after_segment = np.empty((5, size))
        _segment_shape(index, f_slot, seg_rate, seg_gain, seg_slope, felt_segment)
        _segment_shape(index, b_slot, seg_rate, seg_gain, seg_slope, before_segment)
        _segment_shape(index, a_slot, seg_rate, seg_gain, seg_slope, after_segment)
    for a in range(m):
        if shaped is None:
            for i in range(size):
                n = index[i]
                period = first[i] // period_ticks
                b, s_ = period % H, (period + 1) % H
                # A constant segment's value at any tick (its first, say).
                before[i] = segment_value(seg_start[b, n, a], seg_delta[b, n, a], 1.0,
                                          seg_rate[b, n], seg_gain[b, n],
                                          seg_slope[b, n]) if first[i] >= 0 else 0.0
                after[i] = segment_value(seg_start[s_, n, a], seg_delta[s_, n, a], 1.0,
                                         seg_rate[s_, n], seg_gain[s_, n], seg_slope[s_, n])
                felt[i] = segment_value(seg_start[felt_slot, n, a],
                                        seg_delta[felt_slot, n, a], 1.0,
                                        seg_rate[felt_slot, n], seg_gain[felt_slot, n],
                                        seg_slope[felt_slot, n])
        else:
            _segment_ends(index, f_slot, a, seg_start, seg_delta, felt_segment)
            _segment_ends(index, b_slot, a, seg_start, seg_delta, before_segment)
            _segment_ends(index, a_slot, a, seg_start, seg_delta, after_segment)
        _load(index, a, P, V, U, D, Ddot, p, v, u, d, d_dot)
        lim = limit[a]
        current = -1
        for j in range(segment.shape[0]):
            k = segment[j]
            ease = easing[j]
            if k != current:  # a new plan segment: load its end points
                _plan_segment(index, k, a, plan, low, rise)
                current = k
            clock = j + 1.0
            now = 0.0
            if nudge is not None:
                now = nudge[min(tick0 + j, last), a]
            for i in range(size):
                p[i], v[i] = integrate(p[i], v[i], u[i], h)  # the plant under held u_ref
                if shaped is None:
                    # Values loaded first: the choice is a select and the loop vectorises.
                    early, late = before[i], after[i]
                    felt_now = felt[i]
                    delayed = early if j < switch[i] else (late if first[i] + j >= 0 else 0.0)
                else:
                    felt_now, delayed = _shaped_forces(
                        i, j, clock, offset, switch, first, b_valid, felt_segment,
                        before_segment, after_segment)
                if nudge is not None:  # pushed: the push felt now and in the delayed reaction
                    then = first[i] + j
                    pushed_then = nudge[min(max(then, 0), last), a]
                    delayed = delayed + push[i] * (pushed_then if then >= 0 else 0.0)
                    felt_now = felt_now + push[i] * now
                d[i], d_dot[i] = hand_step(d[i], d_dot[i], low[i] + rise[i] * ease, delayed,
                                           felt_now, stiff[i], react[i], f00[i], f01[i], f10[i],
                                           f11[i], g0[i], g1[i], lim)
        _store(index, a, P, V, D, Ddot, p, v, d, d_dot)


@njit(cache=True, error_model="numpy", parallel=True)
def energies(F, F_ref, X2D, dt, force_energy, input_energy, error_energy,
             max_force):  # pragma: no cover - compiled
    """Add each loop's ``‖F‖²dt``, ``‖x2d‖²dt`` and ``‖F − F_ref‖²dt``; keep the largest ``‖F‖``."""
    N, m = F.shape
    for n in prange(N):
        force_sq = 0.0
        command_sq = 0.0
        error_sq = 0.0
        for a in range(m):
            force_sq += F[n, a] * F[n, a]
            command_sq += X2D[n, a] * X2D[n, a]
            error_sq += (F[n, a] - F_ref[n, a]) ** 2
        force_energy[n] += force_sq * dt
        input_energy[n] += command_sq * dt
        error_energy[n] += error_sq * dt
        max_force[n] = max(max_force[n], np.sqrt(force_sq))
# fmt: on
