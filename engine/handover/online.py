"""Online handover for one camera pair: sliding windows in event time, Hungarian per window.

Sightings arrive per camera in time order: *candidates* leave the upstream camera at ``t``,
*templates* enter the downstream camera at ``t`` with a measured speed. Event time is cut
into steps of ``step_s`` seconds (boundaries b = k * step_s). Step b runs once the pair's
clocks allow it: the downstream clock (latest template time seen, or a heartbeat) has reached
``b + lag`` and the upstream clock ``b + lag - t_min``, so every template before ``b + lag``
and every candidate it could take have arrived. The step then

1. costs every open template with ``t < b + lag`` against every open candidate inside the
   absolute gate (engine.handover.fused: timing + signatures, negated log-likelihood ratios),
   solves the Hungarian method with a private "no match" column per template, and refits the
   model on the window's tentative matches a few times (hard EM; the first tentative matches
   take no "no match" unless the template's partner may predate the upstream camera, or a cold
   window under the wide prior would match and learn nothing; the solve: engine.handover.em);
2. re-ranks: every pair also gets the stage-2 evidence (shape, grey level, the grey map
   through the pair's learned photometric response, colour) and the window is solved again;
   templates whose stage-1 best and second-best options lie within ``CLOSE_CALL_NATS``, or
   whose pick the re-rank moved, are the close calls (``stage`` 2);
3. makes final the templates with ``t < b`` (their match, or "no match"); those after b only
   gave context (the look-ahead ``lag``, ``LAG_SIGMAS`` = 8 timing standard deviations of the
   slowest travel time: a template's candidates lie within 4 either side of its prediction,
   and a rival template of one of them reaches 4 further, so conflicts chain two deep; at
   least one step and at most the gate's width; the deviation is the largest the
   learned samples cannot rule out, ``Gaussian1.sigma_upper``, so a fresh pair whose spread
   rests on a few vehicles looks further ahead and decides with more context; while the
   pair has learned from fewer than ``COLD_MATCHES`` confident matches the window also
   reaches the ``COLD_TEMPLATES``-th template from b: the cold start's first decisions wait
   for the vehicles its first fit needs, a bounded look-back of at most ``COLD_MAX_S``);
4. learns from the finalized rows: confident matches (confidence >= ``LEARN_CONFIDENCE``)
   feed the "same vehicle" models, their other gated pairs the "different" models;
5. expires candidates older than ``b - t_max`` (no later template can reach them).

Worked number: step 1 s, sigma 0.04 learned from 50 vehicles (upper 0.04 * exp(2 / sqrt(99))
= 0.0489), 500 m and 40 km/h (t_max = 45 s): lag = 8 * 0.0489 * 45 = 17.6 s, so the template
that entered at 100.4 s is final once the downstream camera has reported 118.6 s (step
b = 101). Every decision depends only on the events and never on
when they arrived, so a batch run, a stream and a stream restarted from its stored events
give the same assignments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from engine.core.errors import InputError

from .em import CLOSE_CALL_NATS, EM_ITERS, Solution, Window, em_solve  # noqa: F401 (the constants, importable here)
from .evidence import decision_evidence
from .fused import EXTRA_FEATURES, GATE_TOLERANCE_S, Limits, PairModel, fisher_z, pair_extras
from .signatures import correlation_matrix
from .times import UNSET as _UNSET
from .times import check_time, next_boundary, stored_time
from .window import confidence as _confidence

LEARN_CONFIDENCE = 0.5
LAG_SIGMAS = 8.0  # look-ahead in timing standard deviations of the slowest travel time (step 3)
COLD_MATCHES = 10.0  # a pair that has learned from fewer confident matches (weights) is cold:
COLD_TEMPLATES = 18  # its window reaches this many templates past the boundary,
COLD_MAX_S = 120.0  # at most this far (seconds)


@dataclass
class Sighting:
    """One vehicle seen by one camera: label, time (s), measured speed (km/h, NaN = none), the
    (D, N) signatures and the stage-2 measurements (``aspect`` = log(h / w) of the crop,
    ``level`` = log mean grey, ``chroma_rg`` / ``chroma_bg`` = log R/G and B/G; NaN = none)."""

    id: str
    t: float
    speed_kmh: float
    signature: np.ndarray
    extras: dict = field(default_factory=dict)


@dataclass
class Decision:
    """A finalized template: its candidate (or None), cost, confidence, deciding stage."""

    template: str
    candidate: str | None
    t: float
    cost: float
    confidence: float
    score: float  # the paper's signature score of the pair (norm of the correlations)
    stage: int  # 1 = timing + signatures decided, 2 = re-ranked close call
    changed: bool  # stage 2 picked another option than stage 1
    step: float  # the step boundary that made it final
    window_end: float  # the downstream clock it waited for: max of b + lag over this and earlier steps
    evidence: dict = field(default_factory=dict)  # engine.handover.evidence: timing z, nats per term


class PairMatcher:
    """The online matcher of one camera pair (state: the model, the last step, the clocks)."""

    def __init__(
        self, limits: Limits, directions: int = 4, step_s: float = 1.0, state: dict | None = None, rerank: bool = True
    ) -> None:
        if not (isinstance(step_s, (int, float)) and 0.05 <= step_s <= 60):
            raise InputError("step must lie between 0.05 and 60 seconds")
        self.limits, self.directions, self.step_s, self.rerank = limits, directions, float(step_s), rerank
        state = state or {}
        self.model = PairModel(directions, state.get("model"))
        self.last_step: float | None = stored_time(state, "last_step", None)
        self.up_clock = float(stored_time(state, "up_clock", -math.inf))
        self.down_clock = float(stored_time(state, "down_clock", -math.inf))
        self.clock_needed = float(stored_time(state, "clock_needed", _UNSET))
        # when the upstream camera began reporting (``begin_upstream``, else its first
        # detection): a partner that passed before it was never seen
        self.up_start = float(stored_time(state, "up_start", _UNSET))
        self.templates: dict[str, Sighting] = {}
        self.candidates: dict[str, Sighting] = {}
        self.taken: set[str] = set()
        self._rows: dict[str, dict] = {}  # template id -> {candidate id: (Fisher z (D,), paper's score)}
        self.stats = {"steps": 0, "stage1": 0, "stage2": 0, "stage2_changed": 0}

    def state_dict(self) -> dict:
        return {
            "model": self.model.to_dict(),
            "last_step": self.last_step,
            "up_clock": self.up_clock if math.isfinite(self.up_clock) else -1e18,
            "down_clock": self.down_clock if math.isfinite(self.down_clock) else -1e18,
            "clock_needed": self.clock_needed if math.isfinite(self.clock_needed) else -1e18,
            "up_start": self.up_start,
        }

    # -- input ----------------------------------------------------------------------------
    def add_candidate(self, s: Sighting, taken: bool = False) -> None:
        check_time(s.t, f"time of detection {s.id!r}")
        self.candidates[s.id] = s
        self.begin_upstream(s.t)  # without a known start, the first detection stands for it
        if taken:
            self.taken.add(s.id)
        self.up_clock = max(self.up_clock, s.t)

    def add_template(self, s: Sighting) -> None:
        check_time(s.t, f"time of detection {s.id!r}")
        if self.last_step is not None and s.t < self.last_step:
            return  # already final (a restart re-adding stored events)
        self.templates[s.id] = s
        self.down_clock = max(self.down_clock, s.t)

    def begin_upstream(self, t: float) -> None:
        """The upstream camera began reporting at ``t`` (its first detection or heartbeat, as the
        caller has stored it): no partner that left it earlier was seen. Kept once set."""
        if self.up_start <= -1e17:
            self.up_start = check_time(t, "the upstream camera's start")

    def heartbeat(self, up: float | None = None, down: float | None = None) -> None:
        """A camera reports it has sent everything up to this time (no traffic is news too)."""
        if up is not None:
            self.up_clock = max(self.up_clock, check_time(up, "heartbeat time"))
        if down is not None:
            self.down_clock = max(self.down_clock, check_time(down, "heartbeat time"))

    # -- stepping -------------------------------------------------------------------------
    @property
    def lag(self) -> float:
        lim = self.limits
        return min(lim.t_max - lim.t_min, max(self.step_s, LAG_SIGMAS * self.model.timing.sigma_upper * lim.t_max))

    def _end(self, b: float) -> float:
        """The window's end for boundary ``b``: ``b + lag``; while the pair is cold, at least to
        the ``COLD_TEMPLATES``-th template from ``b`` (its first decisions wait for the context
        its first fit needs), at most ``b + COLD_MAX_S``. Templates arrive in time order, so
        the end is known once that template (or the downstream clock past the cap) is."""
        end = b + self.lag
        if self.model.timing.n >= COLD_MATCHES:
            return end
        ts = sorted(s.t for s in self.templates.values() if s.t >= b)
        reach = ts[COLD_TEMPLATES - 1] + GATE_TOLERANCE_S if len(ts) >= COLD_TEMPLATES else math.inf
        return max(end, min(reach, b + COLD_MAX_S))

    def next_step(self) -> float | None:
        """The next step boundary (``next_boundary``), or None while no template waits."""
        if not self.templates:
            return None
        return next_boundary(self.last_step, self.step_s, min(s.t for s in self.templates.values()))

    def ready(self) -> bool:
        b = self.next_step()
        if b is None or not self.templates:
            return False
        end = self._end(b)
        return self.down_clock >= end and self.up_clock >= end - self.limits.t_min

    def run(self, max_steps: int | None = None) -> list[Decision]:
        """Every step the clocks allow; the decisions made final, in step order."""
        out: list[Decision] = []
        k = 0
        while self.ready() and (max_steps is None or k < max_steps):
            out += self.step()
            k += 1
        return out

    def flush(self) -> list[Decision]:
        """End of data: every remaining template is decided (clocks to infinity)."""
        self.up_clock = self.down_clock = math.inf
        out = []
        while self.templates:
            out += self.step()
        return out

    # -- one step -------------------------------------------------------------------------
    def _row(self, tpl: Sighting) -> dict[str, tuple[np.ndarray, float]]:
        """Fisher z of the template against its canonical candidate set: every candidate (taken
        or not) inside the absolute gate, in (t, id) order - computed once, so the floating-point
        results never depend on what else was open."""
        row = self._rows.get(tpl.id)
        if row is None:
            lim = self.limits
            cands = sorted((c for c in self.candidates.values() if lim.admits(tpl.t - c.t)), key=lambda c: (c.t, c.id))
            row = {}
            if cands:
                C = np.stack([c.signature[: self.directions] for c in cands])
                r = correlation_matrix(tpl.signature[None, : self.directions], C)[0]
                row = {
                    c.id: (fisher_z(r[k]), float(np.sqrt((r[k].astype(np.float64) ** 2).sum())))
                    for k, c in enumerate(cands)
                }
            self._rows[tpl.id] = row
        return row

    def _speed(self, tpl: Sighting, cand: Sighting) -> float:
        v = [x for x in (tpl.speed_kmh, cand.speed_kmh) if math.isfinite(x) and x > 0]
        return sum(v) / len(v) if v else 3.6 * self.limits.distance_m / (0.5 * (self.limits.t_min + self.limits.t_max))

    def _timing(self, tpl: Sighting, cand: Sighting) -> float:
        """log(observed / predicted travel time) less the learned trend with the measured speed."""
        vm = self._speed(tpl, cand)
        r = math.log((tpl.t - cand.t) * vm / (3.6 * self.limits.distance_m))
        return r - float(self.model.speed.trend(math.log(vm)))

    def _coverage(self, tpl: Sighting, m) -> float:
        """Chance that the template's partner left the upstream camera after it began reporting:
        Phi((predicted departure - start) / (sigma * predicted travel time)). Worked number:
        start 100 s, 500 m at 90 km/h (20 s), sigma 0.04 (0.8 s): a template entering at 125 s
        gives Phi(6.25) = 1.0, one entering at 118 s Phi(-2.5) = 0.006."""
        if self.up_start <= -1e17:
            return 1.0
        lim = self.limits
        v = (
            tpl.speed_kmh
            if math.isfinite(tpl.speed_kmh) and tpl.speed_kmh > 0
            else 3.6 * lim.distance_m / (0.5 * (lim.t_min + lim.t_max))
        )
        travel = 3.6 * lim.distance_m / v * math.exp(m.timing.mu)
        u = (tpl.t - travel - self.up_start) / max(m.timing.sigma * travel, 1e-6)
        return 0.5 * math.erfc(-u / math.sqrt(2.0))

    def _extras(self, tpl: Sighting, cand: Sighting) -> dict[str, float]:
        x = pair_extras(tpl.extras, cand.extras, self.model.grey_map)
        return {f: x[f] for f in EXTRA_FEATURES}

    def _evidence(self, i, k, C, R, S, cost, c0, feas) -> dict:
        return decision_evidence(i, k, [c.id for c in C], self._terms, R, S, cost, c0, feas)

    def step(self) -> list[Decision]:
        """One window step at the next boundary (phases 1-5 above); its final decisions."""
        b = self.next_step()
        if b is None:
            return []
        w = self._window(self._begin(b))  # 1. the window's matrices
        sol = self._em(w)  # 1-2. the EM solve, the re-rank
        final = [i for i, tpl in enumerate(w.T) if tpl.t < b]
        conf, p_none = _confidence(sol.cost, sol.c0, sol.pick, w.feas)
        decisions = self._finalize(b, final, w, sol, conf)  # 3.
        self._learn(final, w, sol, conf, p_none)  # 4.
        self._expire(b)  # 5.
        self.last_step = b
        self.stats["steps"] += 1
        return decisions

    def _begin(self, b: float) -> float:
        """Check that boundary ``b`` advances, expire as skipped steps would have; the window's end."""
        if self.last_step is not None:
            if not b > self.last_step:  # cannot happen within MAX_ABS_TIME_S
                raise InputError(f"the step after {self.last_step:g} s does not advance; recreate the tunnel")
            if b > self.last_step + 1.5 * self.step_s:  # skipped steps: expire as the last of them would have
                self._expire(b - self.step_s)
        end = self._end(b)
        # steps run in order, so a decision also waited for every earlier step's window
        self.clock_needed = max(self.clock_needed, end)
        return end

    def _window(self, end: float) -> Window:
        """Phase 1's matrices: the open templates before ``end`` against the open candidates."""
        lim = self.limits
        T = sorted((s for s in self.templates.values() if s.t < end), key=lambda s: (s.t, s.id))
        C = sorted(
            (c for c in self.candidates.values() if c.id not in self.taken and c.t < end - lim.t_min),
            key=lambda c: (c.t, c.id),
        )
        cidx = {c.id: k for k, c in enumerate(C)}
        nT, nC, D = len(T), len(C), self.directions
        Z = np.full((nT, nC, D), np.nan)
        S = np.zeros((nT, nC))
        R = np.full((nT, nC), np.nan)
        X = {f: np.full((nT, nC), np.nan) for f in EXTRA_FEATURES}
        for i, tpl in enumerate(T):
            row = self._row(tpl)
            for cid, (z, score) in row.items():
                k = cidx.get(cid)
                if k is None:
                    continue
                Z[i, k] = z
                S[i, k] = score
                R[i, k] = self._timing(tpl, C[k])
                for f, x in self._extras(tpl, C[k]).items():
                    X[f][i, k] = x
        feas = np.isfinite(R)
        # a partner still to be found is one of the gated candidates not yet taken: the prior of
        # "no match" spreads over those, not over the ones earlier templates took
        return Window(T, C, Z, S, R, X, feas, feas.sum(1).astype(float))

    def _em(self, w: Window) -> Solution:
        """Phases 1-2 over the window (engine.handover.em); keeps the pair terms for the evidence."""
        sol = em_solve(
            self.model, w, lambda m: np.array([self._coverage(tpl, m) for tpl in w.T]), self.limits, self.rerank
        )
        self._terms = sol.terms
        return sol

    def _finalize(self, b: float, final: list[int], w: Window, sol: Solution, conf: np.ndarray) -> list[Decision]:
        """Phase 3: the decisions of the rows ``final``; their candidates taken, templates closed."""
        T, C, R, S, feas = w.T, w.C, w.R, w.S, w.feas
        cost, c0, pick = sol.cost, sol.c0, sol.pick
        decisions = []
        for i in final:
            tpl, k = T[i], pick[i]
            stage = 2 if sol.close[i] and self.rerank else 1
            self.stats[f"stage{stage}"] += 1
            changed = bool(stage == 2 and sol.pick1[i] != k)
            self.stats["stage2_changed"] += int(changed)
            if k >= 0:
                self.taken.add(C[k].id)
            own, score = (float(cost[i, k]), float(S[i, k])) if k >= 0 else (float(c0[i]), 0.0)
            evidence = self._evidence(i, k, C, R, S, cost, c0, feas)
            candidate = C[k].id if k >= 0 else None
            decisions.append(
                Decision(
                    tpl.id, candidate, tpl.t, own, float(conf[i]), score, stage, changed, b, self.clock_needed, evidence
                )
            )
            del self.templates[tpl.id]
            self._rows.pop(tpl.id, None)
        return decisions

    def _learn(self, final: list[int], w: Window, sol: Solution, conf: np.ndarray, p_none: np.ndarray) -> None:
        """Phase 4: the final rows' confident matches teach "same", their other gated pairs "different"."""
        T, C, Z, R, X, feas = w.T, w.C, w.Z, w.R, w.X, w.feas
        same: dict[str, list] = {"r": [], "x": [], "z": [], "w": [], **{f: [] for f in EXTRA_FEATURES}}
        diff = []
        p_matched = n_cover = 0.0
        for i in final:
            tpl, k = T[i], sol.pick[i]
            if k >= 0 and conf[i] >= LEARN_CONFIDENCE:
                cand = C[k]
                same["r"].append(R[i, k])
                same["x"].append(math.log(self._speed(tpl, cand)))
                same["z"].append(Z[i, k])
                same["w"].append(float(conf[i]))
                self.model.grey_map.add_match(tpl.extras.get("quantiles"), cand.extras.get("quantiles"), float(conf[i]))
                for f in EXTRA_FEATURES:
                    same[f].append(X[f][i, k])
            p_matched += 1.0 - float(p_none[i])
            n_cover += float(sol.cover[i])
            others = feas[i].copy()
            if k >= 0:
                others[k] = False
            diff.append((i, others))
            self.model.grey_map.add_template(
                tpl.extras.get("quantiles"),
                [C[j].extras["quantiles"] for j in np.flatnonzero(feas[i]) if "quantiles" in C[j].extras],
            )
        if final:
            dz = np.concatenate([Z[i][o] for i, o in diff]) if diff else np.zeros((0, self.directions))
            dx = {f: np.concatenate([X[f][i][o] for i, o in diff]) for f in EXTRA_FEATURES}
            # pi = matched / covered; a partner found where coverage said unlikely still counts whole
            self.model.learn(
                {k: np.asarray(v, float) for k, v in same.items()}, {"z": dz, **dx}, max(n_cover, p_matched), p_matched
            )

    def _expire(self, b: float) -> None:
        """Drop candidates no template after boundary ``b`` can reach (older than b - t_max)."""
        for cid in [c.id for c in self.candidates.values() if c.t < b - self.limits.t_max - GATE_TOLERANCE_S]:
            del self.candidates[cid]
            self.taken.discard(cid)
