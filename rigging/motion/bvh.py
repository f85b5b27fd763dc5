"""BVH motion files → numpy (no bpy).

A BVH file has a HIERARCHY (joints with an OFFSET from their parent, a list of CHANNELS and optional
End Sites) and a MOTION block (frame count, frame time and one line of channel values per frame).
Rotation channels are Euler angles in degrees applied in the order they are listed: channels
``Zrotation Xrotation Yrotation`` give the local rotation ``Rz · Rx · Ry`` (a child vector is mapped to
its parent's frame by that product). Position channels, where a joint has them, replace its OFFSET as
its local translation (the way Blender's own importer reads them), so a root's position channels are
its position in the file's world.

Everything the user can get wrong raises :class:`InputError` with the line number.
"""

from dataclasses import dataclass, field

import numpy as np

from ...errors import InputError

_ROT = {"xrotation": 0, "yrotation": 1, "zrotation": 2}
_POS = {"xposition": 0, "yposition": 1, "zposition": 2}


@dataclass
class BVHClip:
    names: list                 # J joint names, parents first
    parents: np.ndarray         # (J,) int, root -1
    offsets: np.ndarray         # (J, 3) local rest offsets (file units)
    end_sites: np.ndarray       # (J, 3) End Site offset of a joint, NaN where it has none
    channels: list              # per joint, tuple of channel names as written
    frame_time: float           # seconds per frame
    rotations: np.ndarray       # (F, J, 3, 3) local rotations relative to the rest pose
    translations: np.ndarray    # (F, J, 3) local translations (OFFSET, or position channels)
    source: str = ""
    warnings: list = field(default_factory=list)

    @property
    def n_frames(self):
        return self.rotations.shape[0]

    @property
    def n_joints(self):
        return len(self.names)

    @property
    def fps(self):
        return 1.0 / self.frame_time

    @property
    def root_positions(self):
        """(F, 3) root position per frame in the file's world."""
        return self.translations[:, 0, :]

    def rest_positions(self):
        """(J, 3) world rest positions (all rotations zero, root at its OFFSET)."""
        P = np.zeros((self.n_joints, 3))
        for j, p in enumerate(self.parents):
            P[j] = self.offsets[j] + (P[p] if p >= 0 else 0.0)
        return P

    def rest_tails(self):
        """(J, 3) world End Site position of each joint, NaN where it has none."""
        return self.rest_positions() + self.end_sites


def euler_to_matrices(angles_deg, axes):
    """Rotation matrices (…×3×3) for Euler angles (…×k, degrees) applied in the order of ``axes``
    (a sequence of 0/1/2 for X/Y/Z): ``R = R_axes[0] · R_axes[1] · …``. Vectorised over ``…``."""
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    batch = a.shape[:-1]
    R = np.broadcast_to(np.eye(3), batch + (3, 3)).copy()
    for k, axis in enumerate(axes):
        c, s = np.cos(a[..., k]), np.sin(a[..., k])
        M = np.zeros(batch + (3, 3))
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        M[..., axis, axis] = 1.0
        M[..., i, i] = c
        M[..., j, j] = c
        M[..., i, j] = -s
        M[..., j, i] = s
        R = R @ M
    return R


class _Tokens:
    """Whitespace tokens of the HIERARCHY part, each with its 1-based line number."""

    def __init__(self, lines, start, stop):
        self.items = []
        for n in range(start, stop):
            for tok in lines[n].replace("{", " { ").replace("}", " } ").split():
                self.items.append((tok, n + 1))
        self.i = 0
        self.last_line = stop

    def next(self, what):
        if self.i >= len(self.items):
            raise InputError(f"BVH file ends too early (line {self.last_line}): expected {what}.")
        tok = self.items[self.i]
        self.i += 1
        return tok

    def peek(self):
        return self.items[self.i][0] if self.i < len(self.items) else None

    def expect(self, word):
        tok, line = self.next(f"'{word}'")
        if tok.upper() != word.upper():
            raise InputError(f"BVH line {line}: expected '{word}', found '{tok}'.")
        return line

    def number(self, what):
        tok, line = self.next(what)
        try:
            return float(tok), line
        except ValueError:
            raise InputError(f"BVH line {line}: {what} must be a number, found '{tok}'.") from None


def _parse_hierarchy(tok):
    names, parents, offsets, end_sites, channels, chan_lines = [], [], [], [], [], []
    line = tok.expect("HIERARCHY")
    kind, line = tok.next("ROOT")
    if kind.upper() != "ROOT":
        raise InputError(f"BVH line {line}: expected 'ROOT', found '{kind}'.")

    def joint(parent):
        name_tok, line = tok.next("a joint name")
        index = len(names)
        names.append(name_tok)
        parents.append(parent)
        end_sites.append([np.nan] * 3)
        tok.expect("{")
        tok.expect("OFFSET")
        offsets.append([tok.number(f"OFFSET of '{name_tok}'")[0] for _ in range(3)])
        tok.expect("CHANNELS")
        count, cline = tok.number(f"channel count of '{name_tok}'")
        if count != int(count) or not 0 <= count <= 6:
            raise InputError(f"BVH line {cline}: joint '{name_tok}' has an invalid channel count {count:g}.")
        chans = []
        for _ in range(int(count)):
            c, cl = tok.next(f"a channel name of '{name_tok}'")
            if c.lower() not in _ROT and c.lower() not in _POS:
                raise InputError(
                    f"BVH line {cl}: joint '{name_tok}' declares {int(count)} channels but '{c}' is not a "
                    "channel name (Xposition … Zrotation).")
            chans.append(c)
        channels.append(tuple(chans))
        chan_lines.append(cline)
        while True:
            t, tl = tok.next(f"'}}' closing joint '{name_tok}'")
            u = t.upper()
            if u == "}":
                return
            if u == "JOINT":
                joint(index)
            elif u == "END":
                tok.expect("Site")
                tok.expect("{")
                tok.expect("OFFSET")
                end_sites[index] = [tok.number(f"End Site OFFSET of '{name_tok}'")[0] for _ in range(3)]
                tok.expect("}")
            else:
                raise InputError(f"BVH line {tl}: unexpected '{t}' inside joint '{name_tok}'.")

    joint(-1)
    if tok.peek() is not None:
        t, tl = tok.next("")
        raise InputError(f"BVH line {tl}: unexpected '{t}' after the hierarchy (one ROOT per file is supported).")
    return names, np.array(parents), np.array(offsets, float), np.array(end_sites, float), channels, chan_lines


MAX_VALUE = 1e6  # largest channel value a motion holds (a million cm, inches or degrees)


def parse_bvh(text, source=""):
    """Parse BVH text into a :class:`BVHClip`. ``source`` (a file name) only labels messages."""
    lines = text.splitlines()
    motion_at = next((n for n, l in enumerate(lines) if l.strip().upper() == "MOTION"), None)
    if motion_at is None:
        if not any(l.strip() for l in lines):
            raise InputError("The BVH file is empty.")
        raise InputError(f"BVH file has no MOTION section (it ends at line {len(lines)}).")
    tok = _Tokens(lines, 0, motion_at)
    if tok.peek() is None or tok.peek().upper() != "HIERARCHY":
        line = tok.items[0][1] if tok.items else 1
        raise InputError(f"BVH line {line}: a BVH file starts with 'HIERARCHY'.")
    try:
        names, parents, offsets, end_sites, channels, _ = _parse_hierarchy(tok)
    except RecursionError:  # the parser recurses per level: a chain of thousands of joints is no skeleton
        raise InputError("BVH hierarchy is nested too deeply (hundreds of joints in one chain): this is not a "
                         "body's skeleton.") from None

    n = motion_at + 1

    def header(key):
        nonlocal n
        while n < len(lines) and not lines[n].strip():
            n += 1
        if n >= len(lines):
            raise InputError(f"BVH file ends too early (line {len(lines)}): expected '{key}'.")
        head, _, value = lines[n].partition(":")
        if " ".join(head.split()).lower() != key.lower():
            raise InputError(f"BVH line {n + 1}: expected '{key}: …', found '{lines[n].strip()}'.")
        try:
            v = float(value)
        except ValueError:
            raise InputError(f"BVH line {n + 1}: '{key}' must be a number, found '{value.strip()}'.") from None
        n += 1
        return v, n

    n_frames, fline = header("Frames")
    if n_frames != int(n_frames) or n_frames < 1:
        raise InputError(f"BVH line {fline}: the frame count must be a positive whole number, found {n_frames:g}.")
    frame_time, tline = header("Frame Time")
    if not frame_time > 0:
        raise InputError(f"BVH line {tline}: the frame time must be positive, found {frame_time:g}.")
    n_frames = int(n_frames)

    width = sum(len(c) for c in channels)
    body = [(k, lines[k]) for k in range(n, len(lines)) if lines[k].strip()]
    if len(body) < n_frames:
        last = body[-1][0] + 1 if body else n
        raise InputError(
            f"BVH file is truncated: 'Frames: {n_frames}' but only {len(body)} frame lines follow "
            f"(the file ends at line {last}).")
    if len(body) > n_frames:
        raise InputError(f"BVH line {body[n_frames][0] + 1}: more frame lines than 'Frames: {n_frames}' announces.")
    counts = np.fromiter((len(l.split()) for _, l in body), dtype=np.int64, count=n_frames)
    bad = np.flatnonzero(counts != width)
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"BVH line {body[k][0] + 1}: expected {width} channel values (the hierarchy declares {width}), "
            f"found {counts[k]}.")
    try:
        data = np.array(" ".join(l for _, l in body).split(), dtype=np.float64).reshape(n_frames, width)
    except ValueError:
        for k, l in body:
            for t in l.split():
                try:
                    float(t)
                except ValueError:
                    raise InputError(f"BVH line {k + 1}: '{t}' is not a number.") from None
        raise
    if not np.all(np.isfinite(data)):
        k = int(np.flatnonzero(~np.isfinite(data).all(axis=1))[0])
        raise InputError(f"BVH line {body[k][0] + 1}: values must be finite numbers.")
    if np.abs(data).max(initial=0.0) > MAX_VALUE:  # kilometres or millions of degrees: not a motion
        k = int(np.flatnonzero((np.abs(data) > MAX_VALUE).any(axis=1))[0])
        raise InputError(f"BVH line {body[k][0] + 1}: values beyond ±{MAX_VALUE:g} are not motion capture "
                         "(the file is damaged or not in any unit a BVH uses).")

    J = len(names)
    rotations = np.empty((n_frames, J, 3, 3))
    translations = np.broadcast_to(offsets, (n_frames, J, 3)).copy()
    col = 0
    for j, chans in enumerate(channels):
        rot_cols, rot_axes = [], []
        for c in chans:
            lc = c.lower()
            if lc in _ROT:
                rot_cols.append(col)
                rot_axes.append(_ROT[lc])
            else:
                translations[:, j, _POS[lc]] = data[:, col]
            col += 1
        rotations[:, j] = euler_to_matrices(data[:, rot_cols], rot_axes) if rot_cols else np.eye(3)
    return BVHClip(list(names), parents, offsets, end_sites, channels, float(frame_time), rotations,
                   translations, source)


def load_bvh(path):
    """Read and parse a BVH file; unreadable or malformed files raise :class:`InputError`."""
    import os

    name = os.path.basename(str(path))
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as f:
            text = f.read()
    except OSError as err:
        raise InputError(f"Cannot read the motion file '{name}': {err.strerror or err}.") from None
    try:
        return parse_bvh(text, source=name)
    except InputError as err:
        raise InputError(f"{name}: {err}") from None


def reoriented(clip, U):
    """The same clip in a frame turned by the rotation ``U`` (e.g. a Z-up file turned Y-up): every offset,
    translation and End Site turned by U, every local rotation conjugated (U R Uᵀ) so the motion is unchanged."""
    from dataclasses import replace

    U = np.asarray(U, dtype=np.float64)
    return replace(clip, offsets=clip.offsets @ U.T, end_sites=clip.end_sites @ U.T,
                   rotations=U @ clip.rotations @ U.T, translations=clip.translations @ U.T,
                   warnings=list(clip.warnings))


def forward(clip, rotations=None, translations=None):
    """World rotations (F×J×3×3) and positions (F×J×3) of a clip (loop over joints, vectorised over frames)."""
    R = clip.rotations if rotations is None else rotations
    T = clip.translations if translations is None else translations
    F, J = R.shape[:2]
    Rw = np.empty_like(R)
    Pw = np.empty((F, J, 3))
    for j, p in enumerate(clip.parents):
        if p < 0:
            Rw[:, j] = R[:, j]
            Pw[:, j] = T[:, j]
        else:
            Rw[:, j] = Rw[:, p] @ R[:, j]
            Pw[:, j] = Pw[:, p] + np.einsum("fab,fb->fa", Rw[:, p], T[:, j])
    return Rw, Pw
