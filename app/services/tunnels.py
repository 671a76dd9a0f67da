"""Streaming handover: tunnels (chains of cameras), detections posted as they happen, final
matches published as each camera pair's window closes.

A tunnel's cameras are ordered by ``position_m``; camera k and k+1 form a pair, matched by
engine.handover.online.PairMatcher (camera k's detections are its candidates, k+1's its
templates, the distance the difference of positions). ``post_events``

1. checks the whole batch (unknown camera, bad numbers or signatures: InputError, nothing
   stored), stores the new detections and the cameras' clocks in one transaction (a label a
   camera already posted is a duplicate, skipped: a client may resend after a lost answer);
2. feeds them to the pairs' matchers and runs every step their clocks allow; each step's final
   matches and the pair's new state are written in one transaction;
3. wakes the server-sent-event streams.

Restart-safe: a matcher not in memory is rebuilt from the database (its state, the detections
it still needs, the partners already taken), so a killed server resumes where the last
committed step ended and redoes the rest identically (the decisions depend only on the
events); the unique constraints on matches make a detection decided once and a partner taken
once. Times are seconds of the cameras' common clock; worked number: cameras at 0 m and
500 m, a vehicle leaving cam1 at 10.0 s and entering cam2 at 32.5 s at a measured 80 km/h is
exactly on time (500 m / 22.5 s = 80 km/h).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Tunnel, TunnelCamera, TunnelEvent, TunnelMatch, TunnelPair
from app.services.tunnel_records import chain_tracks, match_json, sighting, tunnel_json
from engine.core.errors import InputError, NotFoundError
from engine.handover.fused import Limits
from engine.handover.online import PairMatcher, Sighting
from engine.handover.times import check_time


@dataclass
class Detection:
    """A checked detection, ready to store: camera, label, time, speed, (D, N) signatures,
    stage-2 measurements and the crop's bytes (or None)."""

    camera: str
    label: str
    t: float
    speed_kmh: float | None
    signature: np.ndarray
    extras: dict
    crop: bytes | None = None


class TunnelService:
    """One per app: the tunnels' matchers in memory, rebuilt from the database when missing."""

    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self.sessions = sessions
        # One lock per tunnel: a tunnel whose matching is slow never holds up another's posts or
        # reads. ``_guard`` covers only the dict of locks.
        self._guard = threading.Lock()
        self._locks: dict[str, threading.RLock] = {}
        self._matchers: dict[str, dict[str, PairMatcher]] = {}
        self._cams: dict[str, list[TunnelCamera]] = {}
        self.versions: dict[str, int] = {}  # bumped when a tunnel gets new matches or events
        # The largest sequence number the database can hold: a cursor past it is clamped (no row
        # is newer), so 2^63 - 1 answers [] on PostgreSQL's 32-bit serial columns too, not 500.
        bind = sessions.kw.get("bind")
        self.max_seq = 2**31 - 1 if bind is not None and bind.dialect.name == "postgresql" else 2**63 - 1

    # -- tunnels --------------------------------------------------------------------------
    def create(self, name: str, cameras: list[tuple[str, float]], options: dict) -> dict:
        ids = [c for c, _ in cameras]
        if len(cameras) < 2:
            raise InputError("a tunnel needs at least two cameras")
        if len(set(ids)) != len(ids):
            raise InputError("camera ids must be unique within a tunnel")
        pos = sorted(p for _, p in cameras)
        if any(b - a <= 0 for a, b in zip(pos, pos[1:])):
            raise InputError("no two cameras may share a position: consecutive cameras need a distance")
        Limits(1.0, options["v_min_kmh"], options["v_max_kmh"])  # checks the speed limits
        with self.sessions() as s, s.begin():
            t = Tunnel(name=name, options=options)
            s.add(t)
            s.flush()
            cams = [TunnelCamera(tunnel_id=t.id, camera=c, position_m=float(p)) for c, p in cameras]
            s.add_all(cams)
        return tunnel_json(t, sorted(cams, key=lambda c: c.position_m))

    def get(self, tunnel_id: str) -> dict:
        with self.sessions() as s:
            t = s.get(Tunnel, tunnel_id)
            if t is None:
                raise NotFoundError(f"tunnel {tunnel_id!r} does not exist")
            cams = s.scalars(
                select(TunnelCamera).where(TunnelCamera.tunnel_id == tunnel_id).order_by(TunnelCamera.position_m)
            ).all()
            out = tunnel_json(t, list(cams))
            out["events"] = s.scalar(
                select(func.count()).select_from(TunnelEvent).where(TunnelEvent.tunnel_id == tunnel_id)
            )
            out["matches"] = s.scalar(
                select(func.count())
                .select_from(TunnelMatch)
                .where(TunnelMatch.tunnel_id == tunnel_id, TunnelMatch.up_label.is_not(None))
            )
        with self._lock(tunnel_id):
            out["pairs"] = [
                {"upstream": up, **pm.model.summary(), "last_step": pm.last_step}
                for up, pm in self._matchers.get(tunnel_id, {}).items()
            ]
        return out

    def list(self, limit: int = 100) -> list[dict]:
        """The newest tunnels first."""
        with self.sessions() as s:
            ts = s.scalars(select(Tunnel).order_by(Tunnel.created_at.desc()).limit(limit)).all()
            out = []
            for t in ts:
                cams = s.scalars(
                    select(TunnelCamera).where(TunnelCamera.tunnel_id == t.id).order_by(TunnelCamera.position_m)
                ).all()
                out.append(tunnel_json(t, list(cams)))
        return out

    def options(self, tunnel_id: str) -> dict:
        """The tunnel's options (speeds, directions, step); NotFoundError when it does not exist."""
        with self.sessions() as s:
            t = s.get(Tunnel, tunnel_id)
            if t is None:
                raise NotFoundError(f"tunnel {tunnel_id!r} does not exist")
            return dict(t.options)

    def _tunnel(self, s: Session, tunnel_id: str) -> tuple[Tunnel, list[TunnelCamera]]:
        t = s.get(Tunnel, tunnel_id)
        if t is None:
            raise NotFoundError(f"tunnel {tunnel_id!r} does not exist")
        cams = list(
            s.scalars(
                select(TunnelCamera).where(TunnelCamera.tunnel_id == tunnel_id).order_by(TunnelCamera.position_m)
            ).all()
        )
        return t, cams

    # -- matchers ---------------------------------------------------------------------------
    def _load(self, s: Session, tunnel_id: str) -> dict[str, PairMatcher]:
        """The tunnel's pair matchers, rebuilt from the database when not in memory."""
        if tunnel_id in self._matchers:
            return self._matchers[tunnel_id]
        t, cams = self._tunnel(s, tunnel_id)
        opts = t.options
        states = {p.upstream: p.state for p in s.scalars(select(TunnelPair).where(TunnelPair.tunnel_id == tunnel_id))}
        out = {}
        for a, b in zip(cams, cams[1:]):
            lim = Limits(b.position_m - a.position_m, opts["v_min_kmh"], opts["v_max_kmh"])
            pm = PairMatcher(lim, opts["directions"], opts["step_s"], state=states.get(a.camera))
            if a.started_t is not None:
                pm.begin_upstream(a.started_t)
            last = pm.last_step if pm.last_step is not None else -math.inf
            taken = set(
                s.scalars(
                    select(TunnelMatch.up_label).where(
                        TunnelMatch.tunnel_id == tunnel_id,
                        TunnelMatch.up_camera == a.camera,
                        TunnelMatch.up_label.is_not(None),
                    )
                ).all()
            )
            for e in s.scalars(
                select(TunnelEvent)
                .where(
                    TunnelEvent.tunnel_id == tunnel_id,
                    TunnelEvent.camera == a.camera,
                    TunnelEvent.t >= last - lim.t_max - pm.step_s,
                )
                .order_by(TunnelEvent.t, TunnelEvent.label)
            ):
                pm.add_candidate(sighting(e), taken=e.label in taken)
            for e in s.scalars(
                select(TunnelEvent)
                .where(TunnelEvent.tunnel_id == tunnel_id, TunnelEvent.camera == b.camera, TunnelEvent.t >= last)
                .order_by(TunnelEvent.t, TunnelEvent.label)
            ):
                pm.add_template(sighting(e))
            pm.heartbeat(up=a.clock, down=b.clock)
            out[a.camera] = pm
        self._matchers[tunnel_id] = out
        self._cams[tunnel_id] = cams
        return out

    def _lock(self, tunnel_id: str) -> threading.RLock:
        """The tunnel's own lock (made on first use)."""
        with self._guard:
            return self._locks.setdefault(tunnel_id, threading.RLock())

    def forget(self, tunnel_id: str | None = None) -> None:
        """Drop matchers from memory (the next call rebuilds them from the database)."""
        for tid in list(self._matchers) if tunnel_id is None else [tunnel_id]:
            with self._lock(tid):
                self._matchers.pop(tid, None)

    # -- events -----------------------------------------------------------------------------
    def post_events(self, tunnel_id: str, detections: list[Detection], heartbeats: list[tuple[str, float]]) -> dict:
        now = time.time()
        with self._lock(tunnel_id):
            with self.sessions() as s:
                _, cams = self._tunnel(s, tunnel_id)
                known = {c.camera: c for c in cams}
                for d in [*detections, *heartbeats]:
                    cam, t = (d.camera, d.t) if isinstance(d, Detection) else d
                    if cam not in known:
                        raise InputError(f"camera {cam!r} is not one of this tunnel's cameras ({', '.join(known)})")
                    check_time(t, f"time of detection {d.label!r}" if isinstance(d, Detection) else "heartbeat time")
                # the matchers first: a stored state they refuse refuses the batch, nothing stored
                pms = self._load(s, tunnel_id)
                labels = {}
                for d in detections:
                    key = (d.camera, d.label)
                    if key in labels:
                        raise InputError(f"detection {d.label!r} of camera {d.camera!r} appears twice in the batch")
                    labels[key] = d
                existing = set()
                for cam in {d.camera for d in detections}:
                    want = [d.label for d in detections if d.camera == cam]
                    for i in range(0, len(want), 500):
                        existing |= {
                            (cam, x)
                            for x in s.scalars(
                                select(TunnelEvent.label).where(
                                    TunnelEvent.tunnel_id == tunnel_id,
                                    TunnelEvent.camera == cam,
                                    TunnelEvent.label.in_(want[i : i + 500]),
                                )
                            )
                        }
                new = [d for d in detections if (d.camera, d.label) not in existing]
                for d in new:
                    s.add(
                        TunnelEvent(
                            tunnel_id=tunnel_id,
                            camera=d.camera,
                            label=d.label,
                            t=d.t,
                            speed_kmh=d.speed_kmh,
                            signature=d.signature.astype("<f4").tobytes(),
                            sig_shape=list(d.signature.shape),
                            extras=d.extras,
                            crop=d.crop,
                            received_at=now,
                        )
                    )
                clocks, firsts, starts = {}, {}, {}
                for cam, tt in [*((d.camera, d.t) for d in new), *heartbeats]:
                    clocks[cam] = max(clocks.get(cam, -math.inf), tt)
                    firsts[cam] = min(firsts.get(cam, math.inf), tt)
                for cam, tt in clocks.items():
                    c = s.get(TunnelCamera, (tunnel_id, cam))
                    c.clock = tt if c.clock is None else max(c.clock, tt)
                    if c.started_t is None:  # the camera's first post: when it began reporting
                        c.started_t = starts[cam] = firsts[cam]
                s.commit()
            order = [c.camera for c in self._cams[tunnel_id]]
            for cam, tt in starts.items():  # matchers held in memory learn a new start before its detections
                if order.index(cam) + 1 < len(order):
                    pms[cam].begin_upstream(tt)
            late = 0
            for d in sorted(new, key=lambda d: (d.t, d.label)):
                k = order.index(d.camera)
                sight = Sighting(
                    d.label, d.t, math.nan if d.speed_kmh is None else d.speed_kmh, d.signature, dict(d.extras)
                )
                if k + 1 < len(order):
                    pms[d.camera].add_candidate(sight)
                if k > 0:
                    up = pms[order[k - 1]]
                    if up.last_step is not None and d.t < up.last_step:
                        late += 1
                    up.add_template(sight)
            for cam, tt in heartbeats:
                k = order.index(cam)
                if k + 1 < len(order):
                    pms[cam].heartbeat(up=tt)
                if k > 0:
                    pms[order[k - 1]].heartbeat(down=tt)
            decided = self._run(tunnel_id, pms, order)
            self.versions[tunnel_id] = self.versions.get(tunnel_id, 0) + 1
        return {"accepted": len(new), "duplicates": len(detections) - len(new), "late": late, "decided": decided}

    def _run(self, tunnel_id: str, pms: dict[str, PairMatcher], order: list[str]) -> int:
        """Run every ready step of every pair; commit each pair's decisions with its state."""
        total = 0
        for k, up in enumerate(order[:-1]):
            pm = pms[up]
            if not pm.ready():
                continue
            decisions = pm.run()
            now = time.time()
            try:
                with self.sessions() as s, s.begin():
                    for d in decisions:
                        s.add(
                            TunnelMatch(
                                tunnel_id=tunnel_id,
                                up_camera=up,
                                up_label=d.candidate,
                                down_camera=order[k + 1],
                                down_label=d.template,
                                t=d.t,
                                cost=d.cost,
                                confidence=d.confidence,
                                score=d.score,
                                stage=d.stage,
                                window_end=d.window_end,
                                decided_at=now,
                                evidence=d.evidence,
                            )
                        )
                    row = s.get(TunnelPair, (tunnel_id, up))
                    if row is None:
                        s.add(
                            TunnelPair(tunnel_id=tunnel_id, upstream=up, downstream=order[k + 1], state=pm.state_dict())
                        )
                    else:
                        row.state = pm.state_dict()
            except IntegrityError:
                # another process decided these already: trust the database, rebuild from it
                self._matchers.pop(tunnel_id, None)
                raise InputError("this tunnel's matches were written by another process; retry") from None
            except Exception:
                self._matchers.pop(tunnel_id, None)
                raise
            total += sum(d.candidate is not None for d in decisions)
        return total

    # -- reading ----------------------------------------------------------------------------
    def matches(self, tunnel_id: str, since: int = 0, limit: int = 1000, unmatched: bool = False) -> list[dict]:
        since = min(since, self.max_seq)
        with self.sessions() as s:
            self._tunnel(s, tunnel_id)
            q = select(TunnelMatch).where(TunnelMatch.tunnel_id == tunnel_id, TunnelMatch.seq > since)
            if not unmatched:
                q = q.where(TunnelMatch.up_label.is_not(None))
            return [match_json(m) for m in s.scalars(q.order_by(TunnelMatch.seq).limit(limit))]

    def events(self, tunnel_id: str, since: int = 0, limit: int = 1000) -> list[dict]:
        since = min(since, self.max_seq)
        with self.sessions() as s:
            self._tunnel(s, tunnel_id)
            rows = s.execute(
                select(
                    TunnelEvent.seq,
                    TunnelEvent.camera,
                    TunnelEvent.label,
                    TunnelEvent.t,
                    TunnelEvent.speed_kmh,
                    TunnelEvent.crop.is_not(None),
                )
                .where(TunnelEvent.tunnel_id == tunnel_id, TunnelEvent.seq > since)
                .order_by(TunnelEvent.seq)
                .limit(limit)
            ).all()
        return [
            {"seq": r[0], "camera": r[1], "id": r[2], "t": r[3], "speed_kmh": r[4], "has_crop": bool(r[5])}
            for r in rows
        ]

    def crop(self, tunnel_id: str, camera: str, label: str) -> bytes:
        with self.sessions() as s:
            data = s.scalar(
                select(TunnelEvent.crop).where(
                    TunnelEvent.tunnel_id == tunnel_id, TunnelEvent.camera == camera, TunnelEvent.label == label
                )
            )
        if data is None:
            raise NotFoundError(f"no crop stored for detection {label!r} of camera {camera!r}")
        return data

    def tracks(self, tunnel_id: str, limit: int = 1000) -> list[dict]:
        """Each vehicle's chain of detections cam1 -> cam2 -> ..., joined from the matches."""
        with self.sessions() as s:
            _, cams = self._tunnel(s, tunnel_id)
            ms = s.scalars(
                select(TunnelMatch).where(TunnelMatch.tunnel_id == tunnel_id, TunnelMatch.up_label.is_not(None))
            ).all()
        return chain_tracks(ms, len(cams), limit)
