"""A simulated two-camera road tunnel: handover folders rendered with our own templates.

Scene (road frame, metres): X to the right of the traffic, Y along the traffic, Z up; two
lanes with centres at X = -1.75 and +1.75, walls at X = +-5, ceiling lamps every 9 m above the
centre line. Each camera hangs from the ceiling behind the traffic (cam1: 5.2 m high, X = -0.2,
pitched 15.5 deg down, fx 1150 px; cam2: 4.8 m, X = +0.9, 17.5 deg, panned -1.5 deg, fx 950
px; 1280 x 720 frames) and sees vehicles from behind, so azimuth ~180 deg in the contract's
vehicle frame, elevation ~8-20 deg. Only the crop around each vehicle is stored, as the
trackers of a real system would send it: grey, 8-bit, 60-220 px wide.

What differs between the two sightings of one vehicle (the handover problem): distance (scale),
crop box (shifted and scaled by up to ~8 %), lane (20 % change lanes; the viewing angle changes
by ~4 deg typically, by ~10 deg or more for 1 vehicle in 10, ~18 deg at most), lamp phase (the
rear face is lit from behind or from above), lamp colour and power, grey-conversion weights,
exposure, gamma, motion blur, noise, JPEG quality and brake lights. What tells vehicles apart:
the template (compact/sedan/pickup/suv/truck), its length/width/height (each scaled by up to
+-5 %: different models), body paint (a realistic colour mix, so many share a grey level),
window tint, tail-light brightness, and per-vehicle details painted per pixel in vehicle
coordinates: number plate position and glyphs, dark rear bumper, stripes, two-tone roof, rear
stickers, a truck's separately painted box with door seams.

Output (the contract's handover layout): ``cam1/<id>.png`` (candidates), ``cam2/<id>.png``
(templates) with different random ids per camera, ``timing.json``, ``truth.json`` (cam2 id ->
cam1 id) and ``manifest.json`` (every parameter drawn). Arrivals are Poisson (0.5 vehicles/s
by default) with speeds 60-110 km/h, cam2's measured speed carries up to +-5 % error.
``simulate_tunnel(out, 300, seed=0)`` (or ``python -m engine.sim.tunnel OUT``) takes about
20-35 s on one core (one GL thread); seeds 0-2 give crops 61-163 px (cam1) and 81-211 px
(cam2) wide.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

from engine.core.errors import InputError

from .tunnel_scene import LANES_X, RIGS, render_sighting
from .tunnel_vehicles import CATEGORY_WEIGHTS, draw_vehicle, scaled_template

GENERATOR = "vmatch-tunnel-sim-3"


def _hex_ids(rng, n: int, prefix: str) -> list[str]:
    ids, seen = [], set()
    while len(ids) < n:
        s = prefix + "".join(f"{b:02x}" for b in rng.integers(0, 256, 3))
        if s not in seen:
            seen.add(s)
            ids.append(s)
    return ids


def simulate_tunnel(
    out_dir,
    n_vehicles: int = 300,
    seed: int = 0,
    camera_distance_m: float = 500.0,
    arrival_rate_per_s: float = 0.5,
    unpaired: int = 0,
    progress: bool | None = None,
) -> Path:
    """Render a handover folder of ``n_vehicles`` seen by both cameras (+ ``unpaired`` seen by
    only one, alternately cam1 / cam2). Deterministic for a seed. Returns the folder."""
    from engine.templates.registry import list_templates

    if not 1 <= n_vehicles <= 5000 or not 0 <= unpaired <= 5000:
        raise InputError("n_vehicles must lie in [1, 5000] and unpaired in [0, 5000]")
    out = Path(out_dir)
    rng = np.random.default_rng(seed)
    templates = {t.id: t for t in list_templates() if t.id in CATEGORY_WEIGHTS}
    if not templates:
        raise InputError("no built-in vehicle templates are available")
    for cam in ("cam1", "cam2"):
        (out / cam).mkdir(parents=True, exist_ok=True)
    total = n_vehicles + unpaired
    gaps = rng.exponential(1.0 / arrival_rate_per_s, total)
    t_exit = 5.0 + np.cumsum(gaps)
    ids1, ids2 = _hex_ids(rng, total, "a"), _hex_ids(rng, total, "b")
    seen = ["both"] * n_vehicles + [("cam1" if k % 2 == 0 else "cam2") for k in range(unpaired)]
    order = rng.permutation(total)
    seen = [seen[k] for k in order]
    timing, truth, records = {}, {}, []
    it = range(total)
    if progress if progress is not None else sys.stderr.isatty():
        from tqdm import tqdm

        it = tqdm(it, desc="rendering tunnel", file=sys.stderr)
    for i in it:
        veh = draw_vehicle(rng, templates)
        base = templates[veh["category"]]
        tpl = scaled_template(base, np.array(veh["scale_lwh"]), f"tunnel:{seed}:{i}")
        v_avg = rng.uniform(60, 110)
        v2 = v_avg * (1 + rng.normal(0, 0.03))
        lane1 = int(rng.integers(0, 2))
        change = bool(rng.random() < 0.2)
        lane2 = 1 - lane1 if change else lane1
        rec = {
            "category": veh["category"],
            "paint": veh["paint"],
            "dims_lwh_m": [round(x, 3) for x in veh["dims_lwh_m"]],
            "decals": [d["kind"] for d in veh["decals"]],
            "lane_change": change,
            "speed_kmh_true": round(v_avg, 2),
            "seen_by": seen[i],
            "cams": {},
        }
        t_enter = float(t_exit[i] + camera_distance_m / (v_avg / 3.6))
        for rig, lane, vid in ((RIGS[0], lane1, ids1[i]), (RIGS[1], lane2, ids2[i])):
            if seen[i] not in ("both", rig.name):
                continue
            lane_x = LANES_X[lane] + rng.uniform(-0.25, 0.25)
            yaw = rng.normal(0, 0.6) + (rng.uniform(-1.5, 1.5) if change and rig.name == "cam2" else 0.0)
            crop, meta = render_sighting(rig, tpl, veh, lane_x, yaw, rng, seed * 100003 + i)
            cv2.imwrite(str(out / rig.name / f"{vid}.png"), crop)
            meta["id"] = vid
            rec["cams"][rig.name] = meta
            entry = timing.setdefault(vid, {})
            if rig.name == "cam1":
                entry["t_exit_cam1"] = round(float(t_exit[i]), 3)
            else:
                entry["t_enter_cam2"] = round(t_enter, 3)
                entry["speed_kmh_cam2"] = round(float(v2 * (1 + rng.uniform(-0.05, 0.05))), 2)
        if seen[i] == "both":
            truth[ids2[i]] = ids1[i]
        records.append(rec)
    (out / "timing.json").write_text(json.dumps({"camera_distance_m": camera_distance_m, "vehicles": timing}, indent=1))
    (out / "truth.json").write_text(json.dumps(truth, indent=1))
    (out / "manifest.json").write_text(
        json.dumps(
            {
                "generator": GENERATOR,
                "seed": seed,
                "n_vehicles": n_vehicles,
                "unpaired": unpaired,
                "arrival_rate_per_s": arrival_rate_per_s,
                "rigs": [asdict(r) for r in RIGS],
                "conventions": "road frame X right, Y along traffic, Z up (metres); poses are the contract's "
                "vehicle->camera X_cam = R X + t; crops are grey 8-bit",
                "vehicles": records,
            },
            indent=1,
        )
    )
    return out


def cached_tunnel(cache_root, n_vehicles: int = 300, seed: int = 0, **kw) -> Path:
    """``simulate_tunnel`` into ``cache_root/<key>``, reusing a finished folder of the same
    parameters and generator version (tests and benchmarks share one set)."""
    key = hashlib.sha1(json.dumps([GENERATOR, n_vehicles, seed, sorted(kw.items())]).encode()).hexdigest()[:12]
    out = Path(cache_root) / f"tunnel-{n_vehicles}-{seed}-{key}"
    if (out / "DONE").is_file():
        return out
    tmp = out.with_name(out.name + f".tmp{np.random.default_rng().integers(1 << 30)}")
    simulate_tunnel(tmp, n_vehicles, seed, **kw)
    (tmp / "DONE").write_text("ok\n")
    try:
        tmp.rename(out)
    except OSError:  # another process finished first
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m engine.sim.tunnel OUT [--vehicles 300] [--seed 0] [--unpaired 0]``."""
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m engine.sim.tunnel", description="render a simulated tunnel handover folder"
    )
    ap.add_argument("out", help="folder to write (cam1/, cam2/, timing.json, truth.json, manifest.json)")
    ap.add_argument("--vehicles", type=int, default=300, help="vehicles seen by both cameras (default 300)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--unpaired", type=int, default=0, help="extra vehicles seen by one camera only")
    args = ap.parse_args(argv)
    try:
        print(simulate_tunnel(args.out, args.vehicles, args.seed, unpaired=args.unpaired))
    except InputError as exc:
        print(f"tunnel_sim: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
