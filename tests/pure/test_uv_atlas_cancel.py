"""The unwrap checks the job's cancel flag (its progress callback) at least every 0.25 s of work (issue 26).

xatlas charts in native calls that hold the GIL and read no flag, so the bound holds only if the mesh goes
to it in pieces with the progress callback between them. Timed on a 20 k-face torus (no reference package
needed), the size the Add operator's benches use; the old single call took 1-3 s there. "Work" is this
process's CPU time (all its threads: xatlas charts on several), so other processes on a shared machine do not
count; wall time is printed beside it."""

import time

import numpy as np
import pytest

from character_from_photo.texturing import uv_atlas

CHECK_EVERY_S = 0.25


@pytest.fixture(scope="module")
def torus():
    n, m = 100, 100  # 2 n m = 20 000 faces, closed, no poles
    u, w = np.meshgrid(np.arange(n) * 2 * np.pi / n, np.arange(m) * 2 * np.pi / m, indexing="ij")
    r = 1.0 + 0.35 * np.cos(w) + 0.02 * np.sin(7 * u) * np.sin(5 * w)  # a little relief, as a body has
    verts = np.stack([r * np.cos(u), r * np.sin(u), 0.35 * np.sin(w)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    a, b = i * m + j, ((i + 1) % n) * m + j
    c, d = ((i + 1) % n) * m + (j + 1) % m, i * m + (j + 1) % m
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return verts, faces.astype(np.int64)


def test_progress_is_called_at_least_every_quarter_second(torus):
    v, f = torus
    calls = []

    def now():
        return time.process_time(), time.perf_counter()

    t0 = now()
    atlas = uv_atlas.build_atlas(v, f, texture_size=1024, progress=lambda x, s: calls.append(now()))
    times = np.array([t0] + calls + [now()])
    gaps = np.diff(times[:, 0])
    print(f"unwrap {times[-1, 0] - t0[0]:.2f} s CPU ({times[-1, 1] - t0[1]:.2f} s wall), {len(calls)} progress "
          f"calls, longest gap {gaps.max() * 1000:.0f} ms CPU ({np.diff(times[:, 1]).max() * 1000:.0f} ms wall)")
    assert atlas.chart_count > 1
    assert gaps.max() <= CHECK_EVERY_S, (f"{gaps.max():.2f} s of unwrapping without a progress call "
                                         f"(each is the job's cancel check)")


def test_a_cancel_mid_unwrap_stops_it(torus):
    """The job's progress raises once the flag is set: set on the second call, no further xatlas work."""
    class Cancelled(Exception):
        pass

    v, f = torus
    seen = []

    def progress(x, s):
        seen.append(x)
        if len(seen) >= 2:
            raise Cancelled

    with pytest.raises(Cancelled):
        uv_atlas.build_atlas(v, f, texture_size=1024, progress=progress)
    assert 0.0 < seen[-1] < 0.9, f"the second check came at {seen[-1]}, after the charts were all made"
