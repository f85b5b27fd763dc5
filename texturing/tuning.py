"""The tuned numbers of the shared texturing stage (``texturing/``: decimation, UV atlas, bake), one place, grouped by
the module that uses them. Photo texturing's own are in ``texturing/photo/tuning.py``.

Each note says what the value controls and, in brackets, where it was set: ``[hand, ID]``: chosen by hand, no
measurement recorded, in since commit ID (``git show ID``); ``[ID: …]``: set or changed at ID against what is named.
The atlas's measurements are in ``uv_atlas``'s docstring (a 40 k-face body on a 2-core machine), the bake's memory in
``bake``'s (``tools/bench_bake.py --memory``). Fixed facts (sRGB constants, texel centres, the 4 skin influences a
vertex carries, the offered texture sizes) are not here.
"""

# ------------------------------------------------------------------------------------------------------ decimate.py
DEFAULT_TARGET_FACES = 40000  # faces a character is decimated to by default (as pipeline.Options) [hand, fd14fa8]
DECIMATE_AGGRESSIVENESS = 7.0  # fast_simplification's ``agg``: how hard each pass collapses edges [hand, fd14fa8]

# ------------------------------------------------------------------------------------------------------ uv_atlas.py
GUTTER_PX = 4           # texels of clean gutter around every chart at the texture size [hand, fd14fa8]
MAX_CHART_AREA_FRACTION = 1 / 96  # chart area cap × surface [dd9c1df: texel use 0.46; 1/128 0.43; 1/64 0.50, 2× time]
MAX_PART_FACES = 1500   # xatlas gets the mesh in parts of at most this many faces [h26: 6000 → 1500, a cancel point ≤ 0.25 s apart; texel use 0.46 → 0.48]
PIECE_SECONDS = 0.1     # one xatlas charting call gets the parts predicted to take this long (a cancel point between) [h26: 40 k faces, 2 loaded cores: calls 0.1-0.2 s]
PIECE_PACK_SIDE = 128   # texels a side of each such call's rough packing, only to read its charts back at world scale [hand, h26]
CHART_MAX_ITERATIONS = 1  # xatlas's chart-growing iterations, for speed [hand, fd14fa8]
PACK_OVERSHOOT = 1.85   # the first packing request ÷ this: the packed side came out 1.75-1.9× the side asked [h26: charts packed from add_uv_mesh; was 1.4]
PADDING_TEXELS = 2      # xatlas padding between charts (it leaves twice this)… [hand, dd9c1df]
PADDING_TEXELS_LARGE = 1  # …above PADDING_LARGE_ABOVE: 1 texel at half the side packs as cheaply [hand, dd9c1df]
PADDING_LARGE_ABOVE = 2048  # texture side above which the large-texture padding is used [hand, dd9c1df]
REPACK_TRIES = 6        # at most this many repacks to bring the atlas side to the target… [hand, dd9c1df]
SIDE_FROM = 0.85        # …accepted from this fraction of the target side up to it (15 % below) [hand, dd9c1df]
AIM_SHRINK, AIM_GROW = 0.96, 0.99  # a repack aims this much under the target from too large / too small [hand, dd9c1df]
PADDING_TRIES = 3       # then at most this many repacks with one more texel of padding [hand, dd9c1df]

# ---------------------------------------------------------------------------------------------------------- bake.py
BATCH_TEXELS = 1 << 21  # the UV scan's batch budget (texels' worth of arrays at once) [hand, fd14fa8]…
SCAN_ROW_COST = 16      # …a (triangle, row) pair counted as this many texels of it [hand, fd14fa8]
CHUNK_TEXELS = 1 << 18  # texels interpolated / sampled at once: a few MB per float64 array [fccf25d: 4096² 351 MiB]
SAMPLER_CHUNK_TEXELS = 1 << 18  # most texels one call of a colour sampler gets [hand, fd14fa8]
GUTTER_TILE = 512       # the gutter's nearest-texel search works in tiles of this side… [h26: 2048² in one call 0.5-1.4 s]
GUTTER_MARGIN = 32      # …seeing this many texels of its neighbours: exact within this distance of a chart [hand, h26]
GUTTER_BLOCK = 8        # texels farther than that take a texel of the nearest covered block of this side [hand, h26]
GUTTER_ROWS = 256       # rows of the gutter fill's index arithmetic at once [fccf25d: bench_bake --memory]
