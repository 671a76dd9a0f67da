"""Evidence beyond the NMD: what two stored fits say about "same vehicle or not".

Each cue reads what a ``engine.matching.fit.Fit`` already holds (its crop, pose, texel maps,
template scores and template views): nothing here changes a fit or a distance, so the fit
cache (``engine.evaluation.fit_cache``) does not hash this package.

Modules: ``colour`` (the body paint on a scale that compares across images, CIELAB and
ΔE2000), ``shape`` (what the fits say about the vehicle's proportions), ``fusion`` (each cue a
log-likelihood ratio, fused into ``p_same`` with a decision; the fusion's few parameters are
calibrated on one development set and judged on another).
"""
