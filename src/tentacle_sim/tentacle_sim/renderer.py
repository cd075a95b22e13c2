"""The chain and its tags as the overhead camera sees them (for tests and the emulated rig).

A pinhole camera (its :class:`~tentacle_vision.camera.CameraModel`, lens distortion
included) looks down on the table from ``camera_height``, optionally tilted. The links
are drawn as bars and the base as a block; each tag, a real marker image from
``cv2.aruco.generateImageMarker`` with a white quiet zone, is warped into the frame with
``cv2.warpPerspective`` through the homography of its own plane (so a tag lifted off the
table is drawn as such). Then a lighting gradient, lens distortion, Gaussian blur, sensor
noise and optional occluding blobs. Everything random comes from the ``seed``.

Pixel convention: OpenCV's (pixel centres at integer coordinates), the same as the
detector's corners, so the rendered truth and the detection are directly comparable.
"""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from tentacle_model import forward_kinematics

from tentacle_vision import geometry as g
from tentacle_vision.camera import CameraModel
from tentacle_vision.layout import TagLayout

CELL_PX = 8  # texture pixels per marker cell: about twice the on-image cell size at the rig's distance


def default_camera() -> CameraModel:
    """640x480, fx = fy = 600 px (about 56° horizontal field of view), no distortion."""
    return CameraModel(640, 480, np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]]),
                       np.zeros(5), name="overhead")


@dataclasses.dataclass(frozen=True)
class Occluder:
    """An ellipse drawn over the scene: centre (x, y) in the base frame (m), semi-axes (m),
    rotation (rad), grey level (0..255)."""

    centre: tuple[float, float]
    axes: tuple[float, float]
    angle: float = 0.0
    grey: float = 60.0


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """What the camera sees, apart from the joint angles.

    Attributes:
        camera: intrinsics.
        layout: tag map (ids, size, where the tags are meant to be).
        link_lengths: (N,) L, m.
        camera_height: height of the optical centre above the table, m.
        camera_xy: (2,) the point of the table (base frame, m) under the camera.
        camera_tilt: (2,) rotation of the camera about its own x and y axes, rad.
        mounting_errors: id -> (dx, dy, dyaw) of the real tag against the tag map
            (in the link's frame, m, m, rad): what calibration has to find.
        link_width: width of the link bars, m.
        lighting: largest brightness change of the lighting gradient across the frame.
        blur_sigma: Gaussian blur of the optics, px.
        noise_sigma: sensor noise, grey levels.
    """

    camera: CameraModel
    layout: TagLayout
    link_lengths: np.ndarray
    camera_height: float = 0.6
    camera_xy: tuple[float, float] = (0.17, 0.0)
    camera_tilt: tuple[float, float] = (0.0, 0.0)
    mounting_errors: dict = dataclasses.field(default_factory=dict)
    link_width: float = 0.036
    lighting: float = 0.25
    blur_sigma: float = 0.6
    noise_sigma: float = 2.0

    def camera_from_base(self) -> np.ndarray:
        """(4, 4) the base frame in the camera's optical frame. Looking straight down, the
        image's down direction is the base's +x (the straight chain points down the frame)."""
        down = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])  # rows: optical x, y, z in base coordinates
        rot = g.rot_x(self.camera_tilt[0]) @ g.rot_y(self.camera_tilt[1]) @ down
        centre = np.array([self.camera_xy[0], self.camera_xy[1], self.camera_height])
        return g.rigid(rot, -rot @ centre)

    def tag_poses(self, joint_angles) -> dict:
        """id -> (3,) planar pose of each tag in the base frame (mounting errors included)."""
        lay = self.layout
        pts = forward_kinematics(np.asarray(joint_angles, float), self.link_lengths)
        headings = np.cumsum(joint_angles)
        poses = {lay.base_tag_id: g.compose(lay.base_tag_pose, self.mounting_errors.get(lay.base_tag_id, (0, 0, 0)))}
        for j, tag_id in enumerate(lay.link_tag_ids):
            link = np.array([pts[j, 0], pts[j, 1], headings[j]])
            mount = g.compose(lay.link_tag_poses[j], self.mounting_errors.get(tag_id, (0, 0, 0)))
            poses[tag_id] = g.compose(link, mount)
        return poses


def _marker_texture(dictionary, tag_id: int, quiet_cells: int = 1):
    """(texture float32, centre px, metres per px / tag_size): the marker with a white
    quiet zone, pre-blurred against aliasing when it is shrunk into the frame."""
    cells = dictionary.markerSize + 2
    side = cells * CELL_PX
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, side, borderBits=1)
    q = quiet_cells * CELL_PX
    tex = cv2.copyMakeBorder(marker, q, q, q, q, cv2.BORDER_CONSTANT, value=255).astype(np.float32)
    tex = cv2.GaussianBlur(tex, (0, 0), 0.8)
    # pixel i covers [i - 0.5, i + 0.5]: the black square spans [q - 0.5, q + side - 0.5]
    return tex, q + side / 2 - 0.5, 1.0 / side


class Renderer:
    """Renders frames of a :class:`Scene` at given joint angles."""

    def __init__(self, scene: Scene):
        self.scene = scene
        dictionary = scene.layout.aruco_dictionary()
        self.textures = {i: _marker_texture(dictionary, i) for i in scene.layout.ids}
        cam = scene.camera
        self._distort_map = None
        if cam.has_distortion:
            # output (distorted) pixel -> where it lies in the ideal pinhole image
            u, v = np.meshgrid(np.arange(cam.width, dtype=np.float32), np.arange(cam.height, dtype=np.float32))
            ideal = cv2.undistortPoints(np.stack([u, v], -1).reshape(-1, 1, 2), cam.camera_matrix,
                                        cam.distortion, P=cam.camera_matrix).reshape(cam.height, cam.width, 2)
            self._distort_map = (ideal[..., 0].astype(np.float32), ideal[..., 1].astype(np.float32))
        yy, xx = np.mgrid[0:cam.height, 0:cam.width].astype(np.float32)
        self._grid = (xx / cam.width - 0.5, yy / cam.height - 0.5)

    # -- projection ------------------------------------------------------------------
    def project(self, points_base: np.ndarray, z: float = 0.0) -> np.ndarray:
        """(K, 2) base-frame points on the plane z -> (K, 2) ideal (undistorted) pixels."""
        t = self.scene.camera_from_base()
        p = np.hstack([points_base, np.full((len(points_base), 1), z)]) @ t[:3, :3].T + t[:3, 3]
        uv = p @ self.scene.camera.camera_matrix.T
        return uv[:, :2] / uv[:, 2:]

    def project_distorted(self, points_base: np.ndarray) -> np.ndarray:
        """(K, 2) base-frame points -> (K, 2) pixels as the (distorting) camera sees them."""
        t = self.scene.camera_from_base()
        pts = np.hstack([points_base, np.zeros((len(points_base), 1))])
        uv, _ = cv2.projectPoints(pts, cv2.Rodrigues(t[:3, :3])[0], t[:3, 3], self.scene.camera.camera_matrix,
                                  self.scene.camera.distortion)
        return uv.reshape(-1, 2)

    def tag_corner_pixels(self, joint_angles) -> dict:
        """id -> (4, 2) true pixel corners, in detection order."""
        size = self.scene.layout.tag_size
        return {i: self.project_distorted(g.apply(p, g.tag_corners(size)))
                for i, p in self.scene.tag_poses(joint_angles).items()}

    def visible(self, joint_angles, margin_px: float = 8.0, min_separation: float = 1.6) -> bool:
        """All tags inside the frame (with a margin) and apart from each other (centres
        more than ``min_separation`` tag sizes apart), so a configuration can be seen."""
        cam, size = self.scene.camera, self.scene.layout.tag_size
        corners = self.tag_corner_pixels(joint_angles)
        for c in corners.values():
            if np.any(c < margin_px) or np.any(c[:, 0] > cam.width - 1 - margin_px) \
                    or np.any(c[:, 1] > cam.height - 1 - margin_px):
                return False
        centres = np.array([p[:2] for p in self.scene.tag_poses(joint_angles).values()])
        d = np.linalg.norm(centres[:, None] - centres[None], axis=-1) + np.eye(len(centres)) * 1e9
        return bool(d.min() > min_separation * size)

    # -- drawing ---------------------------------------------------------------------
    def _poly(self, img, pts_base, colour):
        px = np.round(self.project(pts_base) * 16).astype(np.int32)  # 4 bits of sub-pixel precision
        cv2.fillConvexPoly(img, px, colour, lineType=cv2.LINE_AA, shift=4)

    def _warp_tag(self, img: np.ndarray, tag_id: int, camera_from_tag: np.ndarray):
        tex, c0, per_px = self.textures[tag_id]
        m = self.scene.layout.tag_size * per_px
        tex_to_tag = np.array([[m, 0, -m * c0], [0, -m, m * c0], [0, 0, 1]])
        h = self.scene.camera.camera_matrix @ camera_from_tag[:3, [0, 1, 3]] @ tex_to_tag
        n = tex.shape[0] - 1
        outline = cv2.perspectiveTransform(np.array([[[0, 0], [n, 0], [n, n], [0, n]]], np.float64), h)[0]
        x0, y0 = np.floor(outline.min(0)).astype(int) - 1
        x1, y1 = np.ceil(outline.max(0)).astype(int) + 2
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, img.shape[1]), min(y1, img.shape[0])
        if x1 <= x0 or y1 <= y0:
            return
        h_roi = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1]]) @ h
        size = (x1 - x0, y1 - y0)
        warped = cv2.warpPerspective(tex, h_roi, size, flags=cv2.INTER_LINEAR, borderValue=0)
        cover = cv2.warpPerspective(np.ones_like(tex), h_roi, size, flags=cv2.INTER_LINEAR, borderValue=0)
        roi = img[y0:y1, x0:x1]
        roi *= (1 - cover)[..., None]
        roi += warped[..., None]

    def render(self, joint_angles, seed: int = 0, occluders=(), tag_tilts: dict | None = None,
               hidden_tags=()) -> np.ndarray:
        """One BGR uint8 frame (height, width, 3).

        Args:
            joint_angles: (N,) θ_J, rad.
            seed: seeds the lighting, table texture and noise.
            occluders: :class:`Occluder` blobs drawn over everything.
            tag_tilts: id -> rotation of that tag about its own x axis, rad (a tag lifted
                off the table, for the plausibility tests).
            hidden_tags: ids not drawn at all (a tag that fell off).
        """
        sc, cam = self.scene, self.scene.camera
        rng = np.random.default_rng(seed)
        table = np.array([150.0, 170.0, 180.0]) + rng.uniform(-15, 15, 3)
        img = np.empty((cam.height, cam.width, 3), np.uint8)
        img[:] = np.clip(table, 0, 255).astype(np.uint8)

        theta = np.asarray(joint_angles, dtype=np.float64)
        pts = forward_kinematics(theta, sc.link_lengths)
        headings = np.cumsum(theta)
        w = sc.link_width / 2
        base = sc.layout.base_tag_pose
        self._poly(img, g.apply(base, [[-0.04, -0.04], [0.04, -0.04], [0.04, 0.04], [-0.04, 0.04]]), (70, 70, 75))
        for j in range(len(theta)):
            pose = (pts[j, 0], pts[j, 1], headings[j])
            bar = g.apply(pose, [[-0.008, -w], [sc.link_lengths[j] - 0.008, -w],
                                 [sc.link_lengths[j] - 0.008, w], [-0.008, w]])
            self._poly(img, bar, (95 + 20 * (j % 2), 100, 110))

        frame = img.astype(np.float32)
        # low-frequency table texture
        frame += cv2.resize(rng.normal(0, 6, (12, 16)).astype(np.float32), (cam.width, cam.height),
                            interpolation=cv2.INTER_CUBIC)[..., None]
        cam_from_base = sc.camera_from_base()
        for tag_id, pose in sc.tag_poses(theta).items():
            if tag_id in hidden_tags:
                continue
            tilt = (tag_tilts or {}).get(tag_id, 0.0)
            base_from_tag = g.rigid(g.rot_z(pose[2]) @ g.rot_x(tilt), [pose[0], pose[1], 0.0])
            self._warp_tag(frame, tag_id, cam_from_base @ base_from_tag)
        for occ in occluders:
            mask = np.zeros((cam.height, cam.width), np.uint8)
            t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
            outline = g.apply((occ.centre[0], occ.centre[1], occ.angle),
                              np.stack([occ.axes[0] * np.cos(t), occ.axes[1] * np.sin(t)], -1))
            px = np.round(self.project(outline) * 16).astype(np.int32)
            cv2.fillPoly(mask, [px], 255, lineType=cv2.LINE_AA, shift=4)
            a = (mask.astype(np.float32) / 255)[..., None]
            frame = frame * (1 - a) + occ.grey * a

        gx, gy = self._grid
        slope = rng.uniform(-1, 1, 2) * sc.lighting
        gain = 1 + slope[0] * gx + slope[1] * gy - 0.3 * sc.lighting * (gx ** 2 + gy ** 2)
        frame *= gain[..., None]
        if self._distort_map is not None:
            frame = cv2.remap(frame, *self._distort_map, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if sc.blur_sigma > 0:
            frame = cv2.GaussianBlur(frame, (0, 0), sc.blur_sigma)
        if sc.noise_sigma > 0:
            # float32 draws directly: a float64 frame of normals was half the render time
            frame += sc.noise_sigma * rng.standard_normal(frame.shape, dtype=np.float32)
        return np.clip(frame + 0.5, 0, 255).astype(np.uint8)


def render_charuco(board, camera: CameraModel, camera_from_board: np.ndarray, seed: int = 0,
                   blur_sigma: float = 0.6, noise_sigma: float = 2.0, px_per_square: int = 60) -> np.ndarray:
    """A ChArUco board seen by ``camera`` (lens distortion included), grey uint8.

    Args:
        board: cv2.aruco.CharucoBoard.
        camera_from_board: (4, 4) the board's frame (OpenCV's: origin at its top-left
            corner, x right, y down the printed image, z into the board) in the camera.
    """
    sx, sy = board.getChessboardSize()
    size = (sx * px_per_square, sy * px_per_square)
    tex = cv2.GaussianBlur(board.generateImage(size, marginSize=0).astype(np.float32), (0, 0), 0.8)
    m = board.getSquareLength() / px_per_square
    tex_to_board = np.array([[m, 0, 0.5 * m], [0, m, 0.5 * m], [0, 0, 1]])
    h = camera.camera_matrix @ camera_from_board[:3, [0, 1, 3]] @ tex_to_board
    rng = np.random.default_rng(seed)
    background = np.float32(rng.uniform(90, 160))
    ideal = cv2.warpPerspective(tex, h, camera.size, flags=cv2.INTER_LINEAR, borderValue=float(background))
    if camera.has_distortion:
        u, v = np.meshgrid(np.arange(camera.width, dtype=np.float32), np.arange(camera.height, dtype=np.float32))
        src = cv2.undistortPoints(np.stack([u, v], -1).reshape(-1, 1, 2), camera.camera_matrix, camera.distortion,
                                  P=camera.camera_matrix).reshape(camera.height, camera.width, 2)
        ideal = cv2.remap(ideal, src[..., 0].copy(), src[..., 1].copy(), cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)
    frame = cv2.GaussianBlur(ideal, (0, 0), blur_sigma) if blur_sigma > 0 else ideal
    frame = frame * np.float32(rng.uniform(0.8, 1.1)) + rng.normal(0, noise_sigma, frame.shape).astype(np.float32)
    return np.clip(frame + 0.5, 0, 255).astype(np.uint8)


def scene_from_files(camera_file, tags_file, design_file, **settings) -> Scene:
    """A :class:`Scene` from the rig's config files (camera_info YAML, tag map, design)
    and any :class:`Scene` field given by keyword."""
    from tentacle_vision.yamlio import read_design

    camera = CameraModel.from_yaml(camera_file) if camera_file else default_camera()
    design = read_design(design_file)
    return Scene(camera=camera, layout=TagLayout.from_yaml(tags_file),
                 link_lengths=np.asarray(design.link_lengths, dtype=np.float64), **settings)
