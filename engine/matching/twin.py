"""The turned-round twin of a flip-ambiguous fit, as a fit of its own (for the matcher).

A fit whose front/rear probability is below ``engine.matching.fit_inputs.TWIN_P`` keeps its
twin's pose (``Fit.twin``: the best pose of the vehicle's other end, engine.pose.front_rear).
``twin_fit`` fits the same image at that pose (no search: the template and pose are given)
on the fit's own match crop, whose intrinsics hold the same camera, so the twin's albedo map
reads the pixels as the other end would. The matcher (engine.matching.match) compares a pair
both ways - the reference relit into the target's pose and into its twin's, and the
reference's twin into the target's - and keeps the lower NMD. Worked case: a red car fitted
front-on with p 0.55 against a rear-view reference scores the NMD of its rear-view twin when
that one is lower. The twin fit is made once per fit object and cached on it.
"""

from __future__ import annotations

from engine.core.errors import InputError


def twin_fit(fit):
    """The fit of ``fit``'s image at its twin's pose (a Fit; cached on ``fit``), or None when
    it keeps no twin (a sure fit, a compact fit, a fit stored before twins existed) or the
    twin's vehicle leaves the crop."""
    twin, crop = getattr(fit, "twin", None), getattr(fit, "crop", None)
    cache = getattr(fit, "_cache", None)
    if twin is None or crop is None or not isinstance(cache, dict):
        return None
    if "twin_fit" not in cache:
        from .fit import fit_image

        try:
            cache["twin_fit"] = fit_image(
                crop, fit.spectrum, intrinsics=fit.crop_intrinsics, model=twin["model"], pose=twin["pose"]
            )
        except InputError:
            cache["twin_fit"] = None
    return cache["twin_fit"]
