"""Procedural vehicle shapes for the built-in templates (our own geometry, no downloads).

A vehicle is a few closed *lofts* (``engine.templates.loft``): rings of cross-sections (in the y-z plane) placed at
stations along x, closed at both ends by rings shrunk to a pole. The main body's
cross-section is a rounded rectangle with tumblehome (the glass sides lean inwards above
the beltline); its bottom and top follow the template's side profile, so the raked
windscreen, sloping hood, roof and trunk come from a list of (x, z) points, and the bottom
is lifted around each axle into a wheel arch. Plan-view corners are rounded. Windows are
body faces relabelled by where they sit (glass sides above the beltline, the windscreen and
rear window on the roof's flat top between given x limits); wheels are revolved tyre+hub
profiles standing in the arches; lights are thin patches on the front and rear ends.

Frame (the contract's): metres, origin on the ground under the centre, +x forward,
+y left, +z up; wheels touch z = 0. Every closed piece is wound counter-clockwise seen
from outside (outward normals), checked by its signed volume. Worked number: the sedan's
body is 4.70 x 1.80 x 1.45 m (4.708 m long with its light lenses), its front wheels stand
at x = +1.38 m with radius 0.31 m.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from engine.core.mesh import PART_LIGHT, PART_WHEEL, PART_WINDOW

from .loft import Detail, Loft, box, wheel


@dataclass
class VehicleSpec:
    """A whole vehicle: lofted pieces, axles, wheel size and light patches."""

    lofts: list
    axles: list  # x of each axle
    wheel_radius: float
    wheel_width: float
    track_half: float  # |y| of the wheels' centre planes
    lights: list  # (x_face, sign (+1 front / -1 rear), y0, y1, z0, z1): mirrored in y
    glass: list = field(default_factory=list)  # (x_face, sign, y0, y1, z0, z1): window patches
    ds_scale: float = 1.0  # big vehicles take coarser triangles (render cost)

    def build(self, det: Detail):
        """(V, F, parts) of the whole vehicle at one level of detail."""
        det = replace(det, ds=det.ds * self.ds_scale)
        Vs, Fs, Ps, off = [], [], [], 0
        for loft in self.lofts:
            loft.axle_z = self.wheel_radius
            V, F, seg, xm = loft.build(det)
            Vs.append(V)
            Fs.append(F + off)
            Ps.append(loft.parts(seg, xm))
            off += len(V)
        for xa in self.axles:
            for side in (1, -1):
                V, F = wheel(xa, side * self.track_half, self.wheel_radius, self.wheel_width, det.wheel_segments)
                Vs.append(V)
                Fs.append(F + off)
                Ps.append(np.full(len(F), PART_WHEEL, np.int8))
                off += len(V)
        patches = [(PART_LIGHT, p, side) for p in self.lights for side in (1, -1)]
        patches += [(PART_WINDOW, p, 1) for p in self.glass]
        for part, (xf, sgn, y0, y1, z0, z1), side in patches:
            ya, yb = sorted((side * y0, side * y1))
            # A thin slab standing 4 mm proud of the end face, sunk 6 mm into it.
            xa, xb = sorted((xf + sgn * 0.004, xf - sgn * 0.006))
            V, F = box((xa, ya, z0), (xb, yb, z1))
            Vs.append(V)
            Fs.append(F + off)
            Ps.append(np.full(len(F), part, np.int8))
            off += len(V)
        return np.vstack(Vs), np.vstack(Fs), np.concatenate(Ps)


# ---- the five built-ins ------------------------------------------------------------------


def _car(
    L,
    W,
    wheelbase,
    front_overhang,
    wheel_r,
    clearance,
    top,
    belt,
    windows,
    *,
    tumble=0.22,
    r_top=0.09,
    plan_front=0.32,
    plan_rear=0.25,
    light_front=(0.5, 0.64),
    light_rear=(0.85, 0.98),
    nose=None,
    tail=None,
):
    xf, xr = L / 2, -L / 2
    ax_f = xf - front_overhang
    ax_r = ax_f - wheelbase
    arch_r = wheel_r + 0.07
    bottom = [
        (xf, nose if nose is not None else clearance + 0.16),
        (xf - 0.25, clearance),
        (xr + 0.25, clearance),
        (xr, tail if tail is not None else clearance + 0.18),
    ]
    body = Loft(
        x_front=xf,
        x_rear=xr,
        top=top,
        bottom=bottom,
        half_width=W / 2,
        belt=belt,
        tumble=tumble,
        r_top=r_top,
        r_bottom=0.06,
        crown=0.03,
        plan_r_front=plan_front,
        plan_r_rear=plan_rear,
        arches=[(ax_f, arch_r), (ax_r, arch_r)],
        windows=windows,
    )
    cap_w = W / 2 - plan_front
    lights = [
        (xf, 1, 0.35 * cap_w + 0.05, cap_w - 0.02) + light_front,
        (xr, -1, 0.35 * (W / 2 - plan_rear) + 0.05, W / 2 - plan_rear - 0.02) + light_rear,
    ]
    return VehicleSpec([body], [ax_f, ax_r], wheel_r, 0.2, W / 2 - 0.13, lights)


def compact() -> VehicleSpec:
    """Hatchback, 4.00 x 1.75 x 1.45 m."""
    # A steep hatch: glass down to 0.98 m, then the tailgate with the lamps at its foot.
    top = [
        (2.00, 0.62),
        (1.96, 0.74),
        (1.75, 0.84),
        (1.20, 0.92),
        (0.32, 1.42),
        (-0.30, 1.45),
        (-1.55, 1.41),
        (-1.84, 0.98),
        (-1.95, 0.90),
        (-2.00, 0.86),
    ]
    belt = [(1.20, 0.92), (-1.6, 1.0)]
    win = {"top": [(1.17, 0.36), (-1.58, -1.81)], "side": [(0.85, -0.12), (-0.22, -1.45)]}
    return _car(
        4.0,
        1.75,
        2.50,
        0.72,
        0.30,
        0.15,
        top,
        belt,
        win,
        light_front=(0.46, 0.56),
        light_rear=(0.68, 0.82),
        plan_rear=0.22,
    )


def sedan() -> VehicleSpec:
    """Three-box saloon, 4.70 x 1.80 x 1.45 m."""
    top = [
        (2.35, 0.60),
        (2.31, 0.72),
        (2.05, 0.81),
        (1.38, 0.92),
        (0.42, 1.42),
        (-0.55, 1.45),
        (-1.05, 1.38),
        (-1.72, 1.03),
        (-2.22, 1.00),
        (-2.35, 0.86),
    ]
    belt = [(1.38, 0.92), (-1.72, 1.02)]
    win = {"top": [(1.35, 0.46), (-1.09, -1.68)], "side": [(1.05, -0.02), (-0.12, -1.22)]}
    return _car(4.7, 1.80, 2.75, 0.97, 0.31, 0.15, top, belt, win, light_front=(0.44, 0.54), light_rear=(0.72, 0.80))


def suv() -> VehicleSpec:
    """Sport-utility vehicle, 4.70 x 1.90 x 1.75 m: tall, boxy, near-vertical tailgate."""
    top = [
        (2.35, 0.72),
        (2.30, 0.92),
        (2.00, 1.03),
        (1.28, 1.12),
        (0.58, 1.72),
        (-0.20, 1.75),
        (-2.05, 1.72),
        (-2.32, 1.50),
        (-2.35, 1.20),
    ]
    belt = [(1.28, 1.12), (-2.2, 1.16)]
    win = {"top": [(1.25, 0.62), (-2.08, -2.31)], "side": [(0.95, 0.12), (0.00, -1.05), (-1.17, -2.08)]}
    return _car(
        4.7,
        1.90,
        2.80,
        0.92,
        0.37,
        0.22,
        top,
        belt,
        win,
        tumble=0.16,
        r_top=0.1,
        plan_front=0.3,
        plan_rear=0.2,
        light_front=(0.56, 0.66),
        light_rear=(0.95, 1.12),
        nose=0.45,
        tail=0.48,
    )


def pickup() -> VehicleSpec:
    """Crew-cab pickup, 5.30 x 1.90 x 1.80 m, with an open cargo bed behind the cab."""
    L, W = 5.3, 1.90
    xf, xr = L / 2, -L / 2
    wheel_r, clearance = 0.40, 0.30
    ax_f, ax_r = 1.65, -1.75
    arch_r = wheel_r + 0.08
    x_cab = -0.45  # cab's rear wall
    top = [
        (xf, 0.80),
        (2.60, 1.02),
        (2.25, 1.12),
        (1.18, 1.22),
        (0.55, 1.78),
        (-0.10, 1.80),
        (-0.40, 1.78),
        (x_cab, 1.70),
    ]
    belt = [(1.18, 1.22), (x_cab, 1.26)]
    cab = Loft(
        x_front=xf,
        x_rear=x_cab,
        top=top,
        bottom=[(xf, 0.52), (xf - 0.3, clearance), (x_cab, clearance)],
        half_width=W / 2,
        belt=belt,
        tumble=0.16,
        r_top=0.09,
        r_bottom=0.06,
        crown=0.03,
        plan_r_front=0.3,
        plan_r_rear=0.0,
        arches=[(ax_f, arch_r)],
        windows={"top": [(1.15, 0.59)], "side": [(0.95, 0.22), (0.10, -0.38)]},
    )
    rail, floor_z, wall = 1.35, 0.92, 0.07
    bed_bottom = [(x_cab, clearance), (xr + 0.25, clearance + 0.05), (xr, 0.55)]
    sides = [
        Loft(
            x_front=x_cab + 0.02,
            x_rear=xr + 0.07,
            top=[(x_cab, rail), (xr, rail)],
            bottom=bed_bottom,
            half_width=wall / 2,
            y_center=s * (W / 2 - wall / 2),
            r_top=0.03,
            r_bottom=0.03,
            arches=[(ax_r, arch_r)],
            min_upper=0.05,
            lite=True,
        )
        for s in (1, -1)
    ]
    # The bed floor spans the rear wheels (their tops stand at 0.80 m).
    floor = Loft(
        x_front=x_cab + 0.02,
        x_rear=xr + 0.07,
        top=[(x_cab, floor_z), (xr, floor_z)],
        bottom=[(x_cab, 0.83), (xr, 0.83)],
        half_width=W / 2 - wall + 0.01,
        r_top=0.02,
        r_bottom=0.03,
        min_upper=0.04,
        lite=True,
        ds_scale=2.0,
    )
    gate = Loft(
        x_front=xr + 0.08,
        x_rear=xr,
        top=[(xr + 0.08, rail), (xr, rail)],
        bottom=[(xr + 0.08, 0.50), (xr, 0.50)],
        half_width=W / 2,
        r_top=0.03,
        r_bottom=0.04,
        min_upper=0.05,
        lite=True,
    )
    lights = [(xf, 1, 0.30, 0.56, 0.62, 0.72), (xr, -1, 0.78, 0.92, 0.85, 1.15)]
    rear_glass = [(x_cab, -1, -0.58, 0.58, 1.36, 1.60)]
    return VehicleSpec(
        [cab] + sides + [floor, gate],
        [ax_f, ax_r],
        wheel_r,
        0.26,
        W / 2 - 0.15,
        lights,
        glass=rear_glass,
        ds_scale=1.15,
    )


def truck() -> VehicleSpec:
    """Box truck, 7.00 x 2.45 x 3.30 m: a cab-over-engine cab and a separate cargo box."""
    L = 7.0
    xf, xr = L / 2, -L / 2
    wheel_r = 0.48
    ax_f, ax_r = 2.55, -1.95
    cab_w, box_w = 2.25, 2.45
    x_cab = 1.55
    top = [(xf, 1.25), (3.46, 1.45), (3.30, 1.60), (3.00, 2.52), (2.85, 2.60), (x_cab, 2.60)]
    cab = Loft(
        x_front=xf,
        x_rear=x_cab,
        top=top,
        bottom=[(xf, 0.45), (x_cab, 0.45)],
        half_width=cab_w / 2,
        belt=[(3.30, 1.60), (x_cab, 1.62)],
        tumble=0.06,
        r_top=0.12,
        r_bottom=0.06,
        crown=0.02,
        plan_r_front=0.22,
        plan_r_rear=0.0,
        arches=[(ax_f, wheel_r + 0.08)],
        windows={"top": [(3.27, 3.02)], "side": [(3.18, 2.10)]},
    )
    cargo = Loft(
        x_front=x_cab - 0.12,
        x_rear=xr,
        top=[(xf, 3.30), (xr, 3.30)],
        bottom=[(xf, 1.08), (xr, 1.08)],
        half_width=box_w / 2,
        r_top=0.05,
        r_bottom=0.04,
        min_upper=0.06,
        lite=True,
    )
    chassis = Loft(
        x_front=x_cab + 0.2,
        x_rear=xr + 0.15,
        top=[(xf, 1.08), (xr, 1.08)],
        bottom=[(xf, 0.55), (xr, 0.55)],
        half_width=0.55,
        r_top=0.02,
        r_bottom=0.03,
        min_upper=0.04,
        lite=True,
        ds_scale=2.5,
    )
    bumper = Loft(
        x_front=xr + 0.2,
        x_rear=xr + 0.05,
        top=[(xf, 0.75), (xr, 0.75)],
        bottom=[(xf, 0.5), (xr, 0.5)],
        half_width=box_w / 2 - 0.05,
        r_top=0.02,
        r_bottom=0.02,
        min_upper=0.04,
        lite=True,
        ds_scale=1.5,
    )
    lights = [(xf, 1, 0.55, 0.85, 0.82, 1.00), (xr, -1, 0.85, 1.12, 1.12, 1.30)]
    return VehicleSpec(
        [cab, cargo, chassis, bumper], [ax_f, ax_r], wheel_r, 0.30, box_w / 2 - 0.25, lights, ds_scale=1.5
    )


CATEGORIES = ("compact", "sedan", "pickup", "suv", "truck")  # the built-ins' ids, in this order
BUILDERS = {"compact": compact, "sedan": sedan, "pickup": pickup, "suv": suv, "truck": truck}
