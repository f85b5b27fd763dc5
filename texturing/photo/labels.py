"""Garments as regions, decided once for the whole character: every vertex of the textured surface gets a label
(a garment, skin or hair: one of the photo's own colour models), the hidden ones by propagation over the surface.

1. The colour models: k-means in CIELAB (``skimage.color.rgb2lab``) on the seen vertices' colours, lightness
   weighted by ``LIGHT_WEIGHT`` (shading moves L* far more than a*, b*); clusters nearer than ``MERGE_DE`` merge
   (one garment under other light), ones with under ``MIN_SHARE`` of the seen surface join their nearest, and a
   smaller one whose colour is a mix of two larger ones' in linear light, lying beside both on the surface, is
   the edge between them (its vertices go to the nearer). Each model is a Gaussian (its mean, one spread): a
   posterior over the labels per seen vertex.
2. The labelling is a random walker with priors on the surface graph (its edges within each part: a part is
   painted only from itself, never from the bare arm beside a torso): ``(L + Λ) x_k = Λ p_k`` per label; edge
   weights 1/length², the part's axis stretched by ``AXIAL_STRETCH`` (a garment is a band round its part), damped
   where the photo shows an edge between two seen vertices (``EDGE_DE``); ``Λ p``: the colour posterior at seen
   vertices (``DATA_WEIGHT`` × their confidence) and the garment layout everywhere (``layout_prior``: per part
   and height, the labels its seen vertices speak for; ``PRIOR_WEIGHT``). A hidden vertex takes the label the
   walk from the seen surface reaches it with most.
3. A front feature is not a garment: per part, along its rest-pose axis (``BIN_M`` bands, the fill's rim
   weights), a run of one label at the part's seen sides with one other label above and below it (letters and a
   number across a jersey, an arm hanging in front of the torso's side, the flowers of a print; a one-band run
   between two others is only their edge) is that label's feature, the labels with less of the sides settled
   first, a garment with features of its own never a feature: its seen vertices speak for the garment around it,
   so it never spreads round the back, whatever its size.
4. A hidden vertex's colour (``texture_fill.fill_colours``): where the fill's band colour is of a label that is
   no garment of the vertex's part at its height (a feature there, or a colour the part never shows near that
   height), a garment's model instead (for a feature, the garment it is a feature of; else the vertex's own
   label): the median of the seen colours of that label's own (not a feature's) on its part, else on the whole
   character, shaded by the photo's light as the fill shades its bands
   (``Matcap``). So a garment's back is a garment's colour, never a front feature's. The head and the hands keep
   the fill's rules.
"""

import numpy as np

from ...geometry.colour import linear_to_srgb, srgb_to_linear
from ...geometry.mesh import adjacency, laplacian, unique_edges
from .matcap import weighted_median
from .tuning import (AXIAL_STRETCH, BIN_M, DATA_WEIGHT, EDGE_DE, KMEANS_K, LIGHT_WEIGHT, MERGE_DE, MIN_SHARE,
                     PRIOR_WEIGHT, RIM_FROM, RIM_PERCENTILE, SMOOTH_BANDS)


def features(srgb):
    """(N, 3) CIELAB of sRGB colours in [0, 1], lightness weighted by ``LIGHT_WEIGHT``."""
    from skimage.color import rgb2lab

    lab = rgb2lab(np.clip(np.asarray(srgb, dtype=np.float64), 0.0, 1.0).reshape(-1, 1, 3)).reshape(-1, 3)
    lab[:, 0] *= LIGHT_WEIGHT
    return lab


class ColourModels:
    """The photo's colour models fitted to the seen colours (module docstring, step 1): ``means`` (K, 3) in
    ``features`` space, ``spread`` (K,) and ``weights`` (K,); ``posterior(colours)`` (N, K)."""

    def __init__(self, colours, adjacency=None):
        from scipy.cluster.vq import kmeans2

        f = features(colours)
        k = min(KMEANS_K, max(1, len(np.unique(np.round(f, 1), axis=0))))
        rng = np.random.default_rng(0)
        means, lab = kmeans2(f, k, minit="++", seed=rng) if k > 1 else (f.mean(0, keepdims=True),
                                                                         np.zeros(len(f), np.int64))
        means, lab = self._merge(f, means, lab, adjacency, np.asarray(colours, dtype=np.float64))
        var = np.array([np.mean(np.sum((f[lab == j] - means[j]) ** 2, axis=1)) / 3.0 for j in range(len(means))])
        self.means = means
        self.spread = np.sqrt(np.maximum(var, 1.0))
        self.weights = np.bincount(lab, minlength=len(means)) / len(lab)

    @staticmethod
    def _merge(f, means, lab, adjacency, colours):
        """Merge clusters nearer than ``MERGE_DE``, then fold ones under ``MIN_SHARE`` into their nearest (loops
        over clusters: a handful)."""
        while True:
            used = np.unique(lab)
            means = np.array([f[lab == j].mean(0) for j in used])
            lab = np.searchsorted(used, lab)
            n = np.bincount(lab, minlength=len(means))
            d = np.linalg.norm(means[:, None] - means[None], axis=2) + np.diag(np.full(len(means), np.inf))
            if len(means) > 1 and d.min() < MERGE_DE:
                a, b = np.unravel_index(np.argmin(d), d.shape)
            elif len(means) > 1 and n.min() < MIN_SHARE * len(lab):
                a = int(np.argmin(n))
                b = int(np.argmin(d[a]))
            else:
                rgb = np.array([srgb_to_linear(colours[lab == j]).mean(0) for j in range(len(means))])
                blend = ColourModels._blend(means, rgb, n, lab, adjacency)
                if blend is None:
                    return means, lab
                # an edge's mixed pixels: each goes to the nearer of the other models
                rest = np.nonzero(np.arange(len(means)) != blend)[0]
                mine = lab == blend
                near = np.argmin(np.linalg.norm(f[mine][:, None] - means[rest][None], axis=2), axis=1)
                lab = lab.copy()
                lab[mine] = rest[near]
                continue
            lab = np.where(lab == a, b, lab)

    @staticmethod
    def _blend(means, rgb, n, lab, adjacency):
        """The smallest cluster that is the edge between two larger ones (the pixels along it mix both): its mean
        within ``MERGE_DE`` of a mix of theirs in linear light (``rgb``: each cluster's mean), and most of its
        points beside points of both on the surface (``adjacency``, the seen points' graph; None: no blend), else
        None."""
        if adjacency is None:
            return None
        for k in np.argsort(n):                       # loops over clusters: a handful
            big = np.nonzero(n > n[k])[0]
            mine = lab == k
            for i in range(len(big)):
                for j in range(i + 1, len(big)):
                    t = np.linspace(0.0, 1.0, 21)[:, None]
                    mix = features(linear_to_srgb((1 - t) * rgb[big[i]] + t * rgb[big[j]]))
                    if np.linalg.norm(mix - means[k], axis=1).min() >= MERGE_DE:
                        continue
                    beside = (adjacency @ (lab == big[i]).astype(float) > 0) & \
                        (adjacency @ (lab == big[j]).astype(float) > 0)
                    if beside[mine].mean() > 0.5:
                        return int(k)
        return None

    def log_likelihood(self, colours):
        f = features(colours)
        d2 = np.sum((f[:, None] - self.means[None]) ** 2, axis=2)
        return np.log(self.weights)[None] - 1.5 * np.log(self.spread ** 2)[None] - 0.5 * d2 / self.spread[None] ** 2

    def posterior(self, colours):
        ll = self.log_likelihood(colours)
        ll -= ll.max(axis=1, keepdims=True)
        p = np.exp(ll)
        return p / p.sum(axis=1, keepdims=True)

    def classify(self, colours):
        return np.argmax(self.log_likelihood(colours), axis=1)


def rim_weights(az):
    """(N,) how much seen points of one part at azimuths ``az`` are its sides (``texture_fill``'s step 1)."""
    ref = max(np.percentile(az, RIM_PERCENTILE), 1.0) if len(az) else 1.0
    return np.clip((az - RIM_FROM * ref) / ((1.0 - RIM_FROM) * ref), 0.0, 1.0)


def feature_owner(labels, parts, s, az, seen, n_labels):
    """(P, K) the label each label's seen vertices speak for on each part (itself, or for a front feature the
    garment around it: module docstring, step 3)."""
    P = int(parts.max()) + 1 if len(parts) else 0
    owner = np.tile(np.arange(n_labels), (P, 1))
    for p in np.unique(parts[seen]):                # a loop over parts (≤ 16)
        idx = np.nonzero((parts == p) & seen)[0]
        if len(idx) < 3:
            continue
        rim = rim_weights(az[idx])
        sel = rim > 0
        if not sel.any():
            continue
        b = ((s[idx][sel] - s[idx][sel].min()) / BIN_M).astype(np.int64)
        # the label at the part's sides per band: the label of most rim weight
        votes = np.zeros((b.max() + 1, n_labels))
        np.add.at(votes, (b, labels[idx][sel]), rim[sel])
        has = votes.sum(axis=1) > 0
        seq = np.argmax(votes[has], axis=1)
        start = np.r_[True, seq[1:] != seq[:-1]]
        runs, size = seq[start], np.diff(np.r_[np.nonzero(start)[0], len(seq)])   # the labels along the axis
        # a one-band run between two others is their edge (its mixed colours), not a garment of its own
        edge = np.r_[False, (size[1:-1] == 1) & (runs[:-2] != runs[2:]), False] if len(runs) > 2 else \
            np.zeros(len(runs), bool)
        runs = runs[~edge]
        runs = runs[np.r_[True, runs[1:] != runs[:-1]]]
        # the labels with less of the part's sides are settled first, and a label another one is a feature of
        # stays a garment (a print's flowers lie between stretches of its ground, not the ground between flowers)
        tot = votes.sum(axis=0)
        for k in np.argsort(tot):                       # loops over labels and runs (a few)
            for i in range(1, len(runs) - 1):
                g = runs[i - 1]
                if runs[i] == k and g == runs[i + 1] and owner[p, g] == g and owner[p, k] == k and \
                        not (owner[p] == k).sum() > 1:
                    owner[p, k] = g
    return owner


def layout_prior(parts, s, az, seen, spoken, n_parts):
    """(V, K) the garment layout's prior: per part and band of its rest-pose axis (``BIN_M``), the labels its seen
    vertices speak for at its sides (``rim_weights``; where no side is seen at that height, at any azimuth: the
    front still shows which garment is there), smoothed over ``SMOOTH_BANDS``; a band without seen vertices takes
    the part's, a part without them the whole character's."""
    from scipy.ndimage import uniform_filter1d

    K = spoken.shape[1]
    out = np.zeros((len(parts), K))
    total = spoken[seen].sum(axis=0)
    for p in range(n_parts):                            # a loop over parts (≤ 16)
        idx = np.nonzero(parts == p)[0]
        if not len(idx):
            continue
        b = ((s[idx] - s[idx].min()) / BIN_M).astype(np.int64)
        h = np.zeros((b.max() + 1, K))
        np.add.at(h, b[seen[idx]], spoken[idx][seen[idx]])
        sides = np.zeros_like(h)
        sv = idx[seen[idx]]
        np.add.at(sides, b[seen[idx]], spoken[sv] * rim_weights(az[sv])[:, None])
        h = np.where(sides.sum(axis=1, keepdims=True) > 0, sides, h)
        if len(h) > 1:
            h = uniform_filter1d(h, size=min(SMOOTH_BANDS, len(h)), axis=0, mode="nearest")
        whole = h.sum(axis=0) if h.sum() > 0 else total
        h = np.where(h.sum(axis=1, keepdims=True) > 0, h, whole[None])
        out[idx] = h[b] / np.maximum(h[b].sum(axis=1, keepdims=True), 1e-12)
    return out


def surface_graph(verts, faces, parts, colours, seen, s):
    """The walker's graph Laplacian: mesh edges within a part (a part is painted only from itself), weights
    1/length², damped between two seen vertices whose colours differ (``EDGE_DE``)."""
    E = unique_edges(faces)
    E = E[parts[E[:, 0]] == parts[E[:, 1]]]
    # lengths with the part's axis stretched (``AXIAL_STRETCH``): a garment is a band round its part (a hem is level
    # in the rest pose), so a label spreads round the part at its height sooner than up or down it
    d2 = np.sum((verts[E[:, 0]] - verts[E[:, 1]]) ** 2, axis=1)
    ds2 = (s[E[:, 0]] - s[E[:, 1]]) ** 2
    w = 1.0 / np.maximum(np.maximum(d2 - ds2, 0.0) + AXIAL_STRETCH ** 2 * ds2, 1e-8)
    both = seen[E[:, 0]] & seen[E[:, 1]]
    f = features(colours[E[both].ravel()]).reshape(-1, 2, 3)
    w[both] *= np.exp(-0.5 * np.sum((f[:, 0] - f[:, 1]) ** 2, axis=1) / EDGE_DE ** 2)
    return laplacian(E, len(verts), w), np.median(w) if len(w) else 1.0


def label_surface(verts, faces, parts, colours, conf, seen, s, az):
    """Label every vertex (module docstring): returns (labels (V,), the ``ColourModels``, the per-label seen
    colour of each part ``part_colours`` (P, K, 3), (V, K) bool: whether the label is a garment of the vertex's part
    at its height, and (P, K) the label each label's seen vertices speak for on each part, ``feature_owner``) or
    None when the photo shows nothing."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    verts = np.asarray(verts, dtype=np.float64)
    parts = np.asarray(parts, dtype=np.int64)
    n = len(verts)
    if seen.sum() < 3:
        return None
    E = unique_edges(faces)
    A = adjacency(E, n).tocsr()
    si = np.nonzero(seen)[0]
    models = ColourModels(colours[seen], A[si][:, si])
    K = len(models.means)
    post = np.zeros((n, K))
    post[seen] = models.posterior(colours[seen])
    raw = np.argmax(post, axis=1)
    owner = feature_owner(raw, parts, s, az, seen, K)
    # a feature's seen vertices speak for the garment around it
    spoken = np.zeros_like(post)
    for k in range(K):                                  # a loop over labels (a handful)
        np.add.at(spoken, (np.arange(n), owner[parts, k]), post[:, k])
    spoken[~seen] = 0.0
    P = owner.shape[0]
    prior = layout_prior(parts, s, az, seen, spoken, P)
    L, w = surface_graph(verts, faces, parts, colours, seen, s)
    lam_data = DATA_WEIGHT * w * np.where(seen, conf, 0.0)
    lam_prior = PRIOR_WEIGHT * w
    lam = lam_data + lam_prior
    rhs = lam_data[:, None] * spoken + lam_prior * prior
    x = splu((L + sp.diags(lam)).tocsc()).solve(rhs)
    labels = np.argmax(x, axis=1)
    # whether each vertex's part may show each label at its height as a garment of its own: not a feature there,
    # and some seen vertex of the part near that height has it
    garment = (owner[parts] == np.arange(K)[None]) & (prior > 0)
    # each label's colour on each part: the median of the seen colours that are that label's own (not a feature's)
    own = seen & (owner[parts, raw] == raw)
    part_colours = np.full((P, K, 3), np.nan)
    grp = parts[own] * K + raw[own]
    med, tot = weighted_median(grp, colours[own], np.ones(int(own.sum())), P * K)
    part_colours = med.reshape(P, K, 3)
    whole, wtot = weighted_median(raw[own], colours[own], np.ones(int(own.sum())), K)
    part_colours = np.where(np.isnan(part_colours), whole[None], part_colours)
    return labels, models, part_colours, garment, owner
