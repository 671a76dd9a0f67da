"""Times the handover matchers accept, and the stored pair state's times checked on load.

Event times are seconds on the cameras' common clock. They must be finite and within
+-``MAX_ABS_TIME_S``: a step loop adds ``step_s`` to the last boundary, and beyond that range
float spacing would swallow the step. Worked number: at t = 1e17 s a double's spacing is 16 s,
so 1e17 + 1 == 1e17; at 1e12 s it is 1.2e-4 s, so even a 0.05 s step advances.
"""

from __future__ import annotations

import math

from engine.core.errors import InputError

# Times (s) the matcher accepts. A double near 1e17 is spaced 16 s apart, so a 1 s step would
# leave b + step == b and the step loop would never advance; within +-1e12 s (31,700 years,
# spacing 1.2e-4 s) even the smallest step (0.05 s) moves every boundary on.
MAX_ABS_TIME_S = 1e12
UNSET = -1e18  # the stored "no clock yet" / "no start yet" sentinel (below every valid time)


def check_time(t: float, what: str = "time") -> float:
    """``t`` as float if finite and within +-``MAX_ABS_TIME_S``; InputError naming ``what``."""
    t = float(t)
    if not (math.isfinite(t) and abs(t) <= MAX_ABS_TIME_S):
        raise InputError(f"{what} must be a finite number of seconds within +-{MAX_ABS_TIME_S:g}, got {t:g}")
    return t


def stored_time(state: dict, key: str, default: float | None) -> float | None:
    """A time of a stored pair state: the sentinel, None or a valid time; InputError (a corrupt
    state is refused, never looped on) otherwise."""
    v = state.get(key, default)
    if v is None or v == UNSET or (key != "last_step" and v == -math.inf):
        return v
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float))
        or not (math.isfinite(v) and abs(v) <= MAX_ABS_TIME_S + 60.0)
    ):
        raise InputError(
            f"the stored state of this camera pair is corrupt ({key} = {v!r} lies outside "
            f"+-{MAX_ABS_TIME_S:g} s); recreate the tunnel"
        )
    return float(v)


def next_boundary(last_step: float | None, step_s: float, t0: float) -> float:
    """The step boundary after ``last_step`` that finalizes the earliest open template ``t0``.

    Boundaries are k * step_s from the first one past ``t0``; steps that would finalize nothing
    are skipped (an empty step learns nothing; PairMatcher.step expires what it would have).
    Worked number: last step 100 s, step 1 s, t0 = 3600.4 s -> 3601 s, not 101 s; t0 = 100.5 s
    -> 101 s. Without a last step: the first boundary past t0, floor(t0 / step_s + 1) * step_s.
    """
    if last_step is None:
        return (math.floor(t0 / step_s) + 1) * step_s
    b = last_step + step_s
    if t0 >= b:
        b += (math.floor((t0 - b) / step_s) + 1) * step_s
    return b
