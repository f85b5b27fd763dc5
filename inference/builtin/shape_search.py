"""Build from the silhouette: the fitted body's gender, weight and muscle phenotypes chosen by a coordinate
search (a grid, then refined around the best value) that maximises the silhouette score against the person mask;
body pixels outside the mask count ``OUTSIDE_PENALTY`` times (clothes only add to a person's outline).
"""

import os

import numpy as np

from ...geometry.raster import silhouette
from .tuning import OUTSIDE_PENALTY, SEARCH_MIN_GAIN, SEARCH_REFINE_STEPS, SEARCH_THREADS, SILHOUETTE_SEARCH


def mask_score(fm, shape, rotmats, trans, mask_small, cam_small, faces):
    """(silhouette score, posed verts) of the body ``fm`` (``anny_eval.FastAnny``) in that shape and pose."""
    verts = fm.posed(shape, rotmats, trans)[0]
    sil = silhouette(verts, faces, cam_small)
    inter = np.logical_and(sil, mask_small).sum()
    outside = np.logical_and(sil, ~mask_small).sum()
    missing = np.logical_and(~sil, mask_small).sum()
    return inter / max(inter + OUTSIDE_PENALTY * outside + missing, 1), verts


def shape_from_silhouette(fm, shape, rotmats, trans, mask_small, cam_small, faces):
    """Coordinate search over the build phenotypes (gender, weight, then muscle) on the silhouette score. The
    candidates of one step are independent, so they are scored in parallel threads (numpy releases the GIL) and
    then compared in order: the same result as one after the other."""
    from concurrent.futures import ThreadPoolExecutor

    names = fm.model.phenotype_names
    best_shape = shape.copy()
    best = mask_score(fm, best_shape, rotmats, trans, mask_small, cam_small, faces)[0]
    with ThreadPoolExecutor(max_workers=max(1, min(SEARCH_THREADS, os.cpu_count() or 1))) as pool:
        def pick(i, values):
            nonlocal best, best_shape
            cands = []
            for v in values:
                s = best_shape.copy()
                s[i] = v
                cands.append(s)
            scores = pool.map(lambda s: mask_score(fm, s, rotmats, trans, mask_small, cam_small, faces)[0], cands)
            for s, score in zip(cands, list(scores)):
                if score > best + SEARCH_MIN_GAIN:
                    best, best_shape = score, s

        for name, grid in SILHOUETTE_SEARCH:
            i = names.index(name)
            pick(i, grid)
            for step in SEARCH_REFINE_STEPS:  # refine around the best value
                pick(i, [c for c in (best_shape[i] - step, best_shape[i] + step) if 0.0 <= c <= 1.0])
    return best_shape
