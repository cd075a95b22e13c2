"""Tag detection with OpenCV's ArUco module (AprilTag 36h11 by default), sub-pixel corners.

Corners come in two stages. OpenCV detects and decodes the tags and refines the corners
with CORNER_REFINE_SUBPIX; on tags some 30 px wide that leaves errors of 0.2-1 px (the
corner of a blurred black square is pulled inwards, and its small window sees the data
cells). :func:`refine_by_edges` then fits a straight line to each of the square's four
outer edges (sub-pixel edge points along the whole side, away from the corners, located
by the area under the brightness profile) and intersects them: the corners of the square
that best explains its edges (errors below 0.15 px on the rendered frames). Both are
measured in bench/bench_vision.py.
"""
from __future__ import annotations

import cv2
import numpy as np


# numpy >= 2 renamed trapz; Ubuntu 24.04's apt numpy (1.26, which an apt Jazzy's messages are
# built against) has only the old name
_trapezoid = getattr(np, "trapezoid", None) or np.trapz

def detector_parameters(corner_refinement: str = "subpix") -> "cv2.aruco.DetectorParameters":
    """Detector parameters: sub-pixel corner refinement on a small window (the tags are
    only some 30 px wide at the rig's distance, so the default 5 px window would reach
    into the neighbouring cells)."""
    methods = {"subpix": cv2.aruco.CORNER_REFINE_SUBPIX, "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
               "contour": cv2.aruco.CORNER_REFINE_CONTOUR, "none": cv2.aruco.CORNER_REFINE_NONE}
    if corner_refinement not in methods:
        raise ValueError(f"corner_refinement: must be one of {sorted(methods)}, got {corner_refinement!r}")
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = methods[corner_refinement]
    p.cornerRefinementWinSize = 3
    p.cornerRefinementMaxIterations = 50
    p.cornerRefinementMinAccuracy = 0.01
    return p


class TagDetector:
    """Finds the tags of one dictionary in a frame.

    ``detect(image)`` returns ``(corners, duplicates, quality)``: corners maps each id
    seen once to its (4, 2) float64 pixel corners (top-left, top-right, bottom-right,
    bottom-left of the marker); duplicates is the set of ids seen more than once
    (ambiguous, so never used); quality maps each id to ``(edge_rms, contrast)``:

    * edge_rms: how far its edge points lie from straight lines (px, the worst of its 4
      edges; inf when an edge could not be traced; NaN without edge refinement);
    * contrast: :func:`marker_contrast` of its cells and quiet zone against the marker
      it decoded as.

    A partly covered tag has a bent or broken edge, or cells of the wrong shade.
    """

    def __init__(self, dictionary, corner_refinement: str = "subpix", edge_refinement: bool = True):
        self.dictionary = dictionary
        self._patterns: dict[int, np.ndarray] = {}
        self._detector = cv2.aruco.ArucoDetector(dictionary, detector_parameters(corner_refinement))
        self.edge_refinement = edge_refinement

    def detect(self, image: np.ndarray):
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        corners, ids, _ = self._detector.detectMarkers(gray)
        found: dict[int, np.ndarray] = {}
        duplicates: set[int] = set()
        if ids is not None:
            for c, i in zip(corners, ids.reshape(-1)):
                i = int(i)
                if i in found:
                    duplicates.add(i)
                found[i] = c.reshape(4, 2).astype(np.float64)
        for i in duplicates:
            del found[i]
        edge_rms = {i: float("nan") for i in found}
        if self.edge_refinement and found:
            ids_found = list(found)
            refined, rms = refine_by_edges(gray, np.stack([found[i] for i in ids_found]))
            found = {i: c for i, c in zip(ids_found, refined)}
            edge_rms = {i: float(r) for i, r in zip(ids_found, rms)}
        quality = {i: (edge_rms[i], marker_contrast(gray, c, self.pattern(i))) for i, c in found.items()}
        return found, duplicates, quality

    def pattern(self, tag_id: int) -> np.ndarray:
        """(cells + 2, cells + 2) expected shades, 1 white, 0 black: the quiet zone, the
        black border and the data bits of marker ``tag_id``."""
        if tag_id not in self._patterns:
            n = self.dictionary.markerSize
            bits = cv2.aruco.Dictionary_getBitsFromByteList(self.dictionary.bytesList[tag_id:tag_id + 1], n)
            self._patterns[tag_id] = np.pad(np.pad(bits.reshape(n, n), 1, constant_values=0), 1, constant_values=1)
        return self._patterns[tag_id]


_SUB = np.array([-0.2, 0.0, 0.2])


def marker_contrast(gray: np.ndarray, corners: np.ndarray, pattern: np.ndarray) -> float:
    """How cleanly a tag's cells show the expected marker: (darkest white sample -
    brightest black sample) / (mean white - mean black), sampled at 3 x 3 points in each
    cell (quiet zone included). 0.4-0.7 for a clean tag at the rig's 4 px per cell; an occluder over any cell or
    over the quiet zone brings it down (negative when a cell has the wrong shade).
    """
    size = pattern.shape[0] - 2  # cells of the black square
    square = np.array([[0, 0], [size, 0], [size, size], [0, size]], np.float32)
    h = cv2.getPerspectiveTransform(square, corners.astype(np.float32))
    centres = np.arange(pattern.shape[0]) - 0.5  # cell k of the padded grid spans [k - 1, k]
    u = (centres[:, None] + _SUB[None, :]).reshape(-1)
    grid = np.stack(np.meshgrid(u, u), -1).reshape(-1, 1, 2)
    px = cv2.perspectiveTransform(grid, h).reshape(1, -1, 2).astype(np.float32)
    values = cv2.remap(gray, px[..., 0], px[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    values = values.astype(np.float32).reshape(len(u), len(u))
    expected = np.repeat(np.repeat(pattern, 3, 0), 3, 1).astype(bool)
    white, black = values[expected], values[~expected]
    span = float(white.mean() - black.mean())
    return float((white.min() - black.max()) / span) if span > 0 else -1.0


def refine_by_edges(gray: np.ndarray, corners: np.ndarray, search_px: float = 2.0, step_px: float = 0.5,
                    max_shift_px: float = 2.0) -> np.ndarray:
    """Corners of dark squares on a light surround from lines fitted to their edges.

    Args:
        gray: (H, W) image.
        corners: (T, 4, 2) initial corners of T squares, px, in order around the square.
        search_px: how far either side of the initial edge to look, px (less than one
            marker cell, so the data cells' edges inside are never reached).
        step_px: sampling step across the edge, px.
        max_shift_px: a refined corner further than this from its initial place is not
            trusted; that square keeps its initial corners.

    Returns:
        ((T, 4, 2) refined corners px, (T,) worst edge RMS px). Each edge point is found
        along the edge's normal in two stages: where the brightness rises fastest from the
        dark inside to the light outside (derivative peak, Gaussian fit of 3 samples),
        then, centred there, the area method (below).
    """
    img = gray.astype(np.float32)
    t_count, _, _ = corners.shape
    a = corners
    b = np.roll(corners, -1, axis=1)
    side = b - a
    length = np.linalg.norm(side, axis=-1, keepdims=True)
    direction = side / length
    normal = np.stack([direction[..., 1], -direction[..., 0]], -1)
    centre = corners.mean(1, keepdims=True)
    outward = np.sign(np.sum(normal * ((a + b) / 2 - centre), -1, keepdims=True))
    normal = normal * outward
    m = 12
    along = np.linspace(0.15, 0.85, m)
    offsets = np.arange(-search_px, search_px + 1e-9, step_px)
    # (T, 4, m, S, 2) sample positions
    base = a[:, :, None, :] + along[None, None, :, None] * side[:, :, None, :]
    pts = base[:, :, :, None, :] + offsets[None, None, None, :, None] * normal[:, :, None, None, :]
    flat = pts.reshape(1, -1, 2).astype(np.float32)
    samples = cv2.remap(img, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE).reshape(pts.shape[:-1])
    deriv = samples[..., 2:] - samples[..., :-2]  # centred, at offsets[1:-1]
    k = np.clip(np.argmax(deriv, -1), 1, deriv.shape[-1] - 2)
    y0 = np.take_along_axis(deriv, (k - 1)[..., None], -1)[..., 0]
    y1 = np.take_along_axis(deriv, k[..., None], -1)[..., 0]
    y2 = np.take_along_axis(deriv, (k + 1)[..., None], -1)[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        l0, l1, l2 = (np.log(np.maximum(y, 1e-3)) for y in (y0, y1, y2))
        frac = 0.5 * (l0 - l2) / (l0 - 2 * l1 + l2)
    frac = np.where(np.isfinite(frac) & (np.abs(frac) <= 1), frac, 0.0)
    s = offsets[1:-1][k] + frac * step_px
    valid = y1 > 8.0  # a real edge: rises by some grey levels
    # second stage, centred on that edge: the area method (edge = where a step of the
    # end levels would leave the same area under the profile). The derivative peak of an
    # interpolated profile is pulled towards the pixel grid ("pixel locking"), which
    # turns a nearly axis-aligned edge towards the axis; the area is not.
    half = 2.0
    fine = np.arange(-half, half + 1e-9, 0.25)
    centres = base + s[..., None] * normal[:, :, None, :]
    pts2 = centres[:, :, :, None, :] + fine[None, None, None, :, None] * normal[:, :, None, None, :]
    flat2 = pts2.reshape(1, -1, 2).astype(np.float32)
    prof = cv2.remap(img, flat2[..., 0], flat2[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).reshape(pts2.shape[:-1])
    dark, light = prof[..., :2].mean(-1), prof[..., -2:].mean(-1)
    rise = light - dark
    with np.errstate(divide="ignore", invalid="ignore"):
        norm_prof = (prof - dark[..., None]) / rise[..., None]
    area = _trapezoid(norm_prof, fine, axis=-1)
    s2 = half - area
    valid &= (rise > 8.0) & (np.abs(s2) < 1.0)
    edge_pts = centres + np.where(valid, s2, 0.0)[..., None] * normal[:, :, None, :]

    out = corners.astype(np.float64).copy()
    worst = np.full(t_count, np.inf)
    for t in range(t_count):
        lines, rms = [], 0.0
        for e in range(4):
            p = edge_pts[t, e][valid[t, e]]
            if len(p) < m - 2:  # a broken edge: part of it is hidden
                break
            c = p.mean(0)
            _, sv, vt = np.linalg.svd(p - c)
            lines.append((c, vt[0]))  # the edge's direction (total least squares)
            rms = max(rms, float(sv[1] / np.sqrt(len(p))))
        if len(lines) < 4:
            continue
        new = np.empty((4, 2))
        for k_corner in range(4):
            (c1, u1), (c2, u2) = lines[k_corner - 1], lines[k_corner]  # edges meeting at corner k
            mat = np.array([u1, -u2]).T
            if abs(np.linalg.det(mat)) < 1e-6:
                break
            lam = np.linalg.solve(mat, c2 - c1)
            new[k_corner] = c1 + lam[0] * u1
        else:
            if np.all(np.linalg.norm(new - corners[t], axis=-1) <= max_shift_px):
                out[t] = new
                worst[t] = rms
    return out, worst
