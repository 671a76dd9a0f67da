"""Matching fits: NMD ordering over a grid of poses x lights x confusers, per-texel benefit,
batched scoring equals one-by-one, the colour term of "full", the Cycles development
galleries with known poses, errors."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from engine.core.camera import Intrinsics, Pose, look_at
from engine.core.errors import InputError
from engine.core.imageio import read_image
from engine.core.sh import direction_from_angles, sh_from_light
from engine.matching.fit import fit_image
from engine.matching.match import (
    COMPARE,
    FULL_COLOUR_WEIGHT,
    METHODS,
    match_fits,
    nmd_against_many,
    preview_relit,
    preview_target_rerendered,
)
from engine.photometry.relight import relight_texels
from engine.render.renderer import get_renderer
from engine.sim.synth import make_background, render_image
from engine.templates.registry import get_template
from tests.engine.texels import two_tone_texels

K = Intrinsics.default(320, 240)
RED, BLUE, GREEN = (0.6, 0.15, 0.1), (0.12, 0.2, 0.55), (0.2, 0.5, 0.2)


def _sh(light, intensity=1.0, ambient=0.2, C=3):
    return np.repeat(sh_from_light(direction_from_angles(*light), intensity, ambient), C, axis=0)


def _fit(model, albedo, az, light, el=15, intensity=1.0, ambient=0.2, seed=0):
    pose = look_at(az, el, 9.0)
    s = render_image(
        get_template(model),
        pose,
        K,
        albedo,
        _sh(light, intensity, ambient, len(albedo)),
        background="clutter",
        noise_std=0.004,
        seed=seed,
    )
    return fit_image(s.image, "visible" if len(albedo) == 3 else "nir", model=model, pose=pose)


def _texel_image(model, texels, az, light, el=15, seed=0):
    """A synthetic image of ``model`` painted per triangle (our own renderer use)."""
    tpl = get_template(model)
    pose = look_at(az, el, 9.0)
    g = get_renderer().render(tpl.render, pose, K)
    img = make_background("clutter", K.height, K.width, 3, np.random.default_rng(seed))
    img[g.mask] = relight_texels(texels, g, _sh(light))[g.mask]
    img = np.clip(img + np.random.default_rng(seed).normal(0, 0.004, img.shape), 0, 1).astype(np.float32)
    return fit_image(img, "visible", model=model, pose=pose)


@pytest.fixture(scope="module")
def grid():
    """Reference: a red sedan; targets: the same sedan and three confusers (blue sedan, red
    SUV, green compact) under 3 poses x 2 lights (intensity and ambient change too)."""
    ref = _fit("sedan", RED, 30, (20, 50))
    cases = {}
    for (az, el), (light, inten, amb) in itertools.product(
        [(75, 15), (150, 20), (335, 25)], [((150, 30), 0.8, 0.15), ((300, 60), 1.2, 0.3)]
    ):
        cases[(az, light)] = {
            name: _fit(model, alb, az, light, el, inten, amb, seed=az)
            for name, (model, alb) in {
                "same": ("sedan", RED),
                "colour": ("sedan", BLUE),
                "template": ("suv", RED),
                "both": ("compact", GREEN),
            }.items()
        }
    return ref, cases


@pytest.mark.parametrize(
    "method,compare",
    [("full", "rerendered"), ("uniform_albedo", "rerendered"), ("full", "image"), ("uniform_albedo", "image")],
)
@pytest.mark.slow
def test_same_vehicle_is_clearly_nearer_than_every_confuser(grid, method, compare):
    ref, cases = grid
    for key, targets in cases.items():
        d = {name: float(nmd_against_many(t, [ref], method, compare)[0]) for name, t in targets.items()}
        assert np.isfinite(d["same"]), (key, d)
        others = min(v for k, v in d.items() if k != "same")
        assert d["same"] < 0.5 * others, (method, key, d)


@pytest.mark.slow
def test_relighting_beats_raw_colours_across_light_changes(grid):
    """Without illumination handling the same car under another light drifts much further."""
    ref, cases = grid
    full = [nmd_against_many(t["same"], [ref], "full")[0] for t in cases.values()]
    raw = [nmd_against_many(t["same"], [ref], "no_illumination")[0] for t in cases.values()]
    assert np.median(raw) > 3 * np.median(full)


@pytest.mark.slow
def test_batched_scores_equal_one_by_one(grid):
    ref, cases = grid
    target = cases[(75, (150, 30))]["same"]
    refs = [ref] + [t for t in cases[(150, (300, 60))].values()]
    for method, compare in itertools.product(METHODS, COMPARE):
        batch = nmd_against_many(target, refs, method, compare)
        single = [match_fits(r, target, method, compare).nmd for r in refs]
        assert np.allclose(batch, single, rtol=1e-5), (method, compare, batch, single)


@pytest.mark.slow
def test_match_result_images(grid):
    ref, cases = grid
    target = cases[(75, (150, 30))]["same"]
    res = match_fits(ref, target, "full")
    h, w = target.crop.shape[:2]
    assert res.relit.shape == (h, w, 3) and res.mask.shape == (h, w)
    assert res.common_pixels > 500 and np.isfinite(res.relit[res.mask]).all()
    assert np.isnan(res.relit[~res.mask]).all()
    # The relit reference looks like the target image where both are seen.
    assert np.abs(res.relit[res.mask] - target.crop[res.mask]).mean() < 0.03
    for p in (preview_relit(res, target), preview_target_rerendered(res, target)):
        assert p.shape == (h, w, 3) and np.isfinite(p).all()


def test_per_texel_albedo_tells_two_tone_from_one_tone():
    """A two-tone car (white upper body) against the one-tone red car: 'full' separates them,
    the paper's uniform albedo (dominated by the red majority) barely does."""
    one = two_tone_texels(get_template("sedan"), RED, RED)
    two = two_tone_texels(get_template("sedan"), RED, (0.85, 0.85, 0.85))
    ref_one = _texel_image("sedan", one, 30, (20, 50))
    ref_two = _texel_image("sedan", two, 30, (20, 50), seed=1)
    ok = 0
    for az, light in [(70, (150, 30)), (330, (300, 60))]:
        tgt_two = _texel_image("sedan", two, az, light, seed=az)
        full = nmd_against_many(tgt_two, [ref_two, ref_one], "full")
        uni = nmd_against_many(tgt_two, [ref_two, ref_one], "uniform_albedo")
        assert full[0] < 0.5 * full[1], full
        ok += (full[1] - full[0]) > 2 * abs(uni[1] - uni[0])
    assert ok == 2


def test_nir_fits_match_and_spectra_do_not_mix():
    a = _fit("truck", (0.6,), 30, (20, 50))
    b = _fit("truck", (0.6,), 80, (150, 30), intensity=0.7)
    c = _fit("sedan", (0.6,), 80, (150, 30), intensity=0.7)
    d = nmd_against_many(b, [a, c], "full")
    assert d[0] < 0.5 * d[1]
    vis = _fit("truck", RED, 30, (20, 50))
    with pytest.raises(InputError, match="nir"):
        match_fits(vis, b)


@pytest.mark.slow
def test_full_is_the_pattern_distance_combined_with_the_colour_distance(grid):
    ref, cases = grid
    target = cases[(150, (300, 60))]["same"]
    refs = [ref, cases[(75, (150, 30))]["colour"]]
    pattern = nmd_against_many(target, refs, "full", colour_weight=0.0)
    colour = nmd_against_many(target, refs, "average_texture")
    full = nmd_against_many(target, refs, "full")
    assert np.allclose(full, np.sqrt(pattern**2 + FULL_COLOUR_WEIGHT * colour**2))
    assert match_fits(refs[1], target, "full", colour_weight=0.0).nmd == pytest.approx(pattern[1], rel=1e-5)
    assert pattern[0] < 0.5 * pattern[1]  # the texel pattern alone still tells red from blue


def _cycles_subset(root, per_vehicle):
    """The first ``per_vehicle`` images of each Cycles gallery vehicle, fitted with the
    template of its category at its true pose and intrinsics (manifest.json)."""
    man = json.loads((root / "manifest.json").read_text())
    category = {v["vehicle_id"]: v["category"] for v in man["vehicles"]}
    fits, labels, seen = [], [], {}
    for rec in man["images"]:
        vid = rec["vehicle_id"]
        seen[vid] = seen.get(vid, 0) + 1
        if seen[vid] > per_vehicle:
            continue
        k = rec["intrinsics"]
        K_i = Intrinsics(k["fx"], k["fy"], k["cx"], k["cy"], rec["width"], rec["height"])
        pose = Pose(np.array(rec["pose"]["R"]), np.array(rec["pose"]["t"]))
        fits.append(
            fit_image(
                read_image(root / rec["file"], "visible"), "visible", intrinsics=K_i, model=category[vid], pose=pose
            )
        )
        labels.append(vid)
    return fits, np.array(labels)


def _nearest_neighbour_rate(fits, labels, method, **options):
    hits = []
    for i, target in enumerate(fits):
        js = [j for j in range(len(fits)) if j != i]
        d = nmd_against_many(target, [fits[j] for j in js], method, **options)
        hits.append(labels[js[int(np.argmin(np.where(np.isfinite(d), d, np.inf)))]] == labels[i])
    return float(np.mean(hits))


@pytest.mark.slow
def test_full_wins_on_cycles_renders_with_known_poses(shared_data):
    """Path-traced Kenney cars (glossy paint, templates that do not fit them): with 3 images
    per vehicle (24), nearest-neighbour rates measured: full 1.00 (its pattern term alone
    1.00), average texture 1.00, uniform albedo 0.875; the raw per-texel albedo "full" used
    before scored 0.58. Margin: one miss. The whole set: bench/bench_methods_cycles.py."""
    fits, labels = _cycles_subset(shared_data / "cycles-dev" / "galleries", per_vehicle=3)
    rates = {m: _nearest_neighbour_rate(fits, labels, m) for m in ("full", "average_texture", "uniform_albedo")}
    pattern = _nearest_neighbour_rate(fits, labels, "full", colour_weight=0.0)
    assert rates["full"] >= 0.95 and pattern >= 0.9, (rates, pattern)
    assert rates["full"] >= max(rates.values()), rates


@pytest.mark.slow
def test_unknown_method_is_an_input_error(grid):
    ref, cases = grid
    with pytest.raises(InputError, match="method"):
        match_fits(ref, ref, "telepathy")
    with pytest.raises(InputError, match="compare"):
        nmd_against_many(ref, [ref], "full", compare="vibes")
    with pytest.raises(InputError, match="colour_weight"):
        match_fits(ref, ref, "full", colour_weight=-1.0)
