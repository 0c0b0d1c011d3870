"""The renderer: frames of the true scene through the camera, with their ground truth.

How a frame is made
-------------------
1. Static background, once per renderer: every pixel's viewing ray (exact camera model:
   undistortion, ray-plane intersection) meets the floor; the floor, its lines, boundary band,
   texture and floor markers are supersampled ``n x n`` per pixel and averaged (box filter).
2. Per frame, per robot, only the robot's image region is rendered: at each time sample of the
   exposure window the rays are intersected with the robot's boxes (chassis with the marker on
   its top plate at the marker's real height, two wheels), so perspective, lens distortion and
   parallax are exact; pixels whose four corners see the same surface take its colour, the
   others are supersampled ``n x n``; the time samples are averaged (motion blur).
3. The optics blur (``psf_sigma``, a Gaussian point-spread function over the whole image;
   the static background is blurred once, then only the robots' regions per frame).
4. The sensor (:mod:`wmrlab.sim_camera.sensor`): lighting gain, shot and read noise, 8-bit
   quantisation, optional DV coding and JPEG; optional interlacing renders the robots once per
   field at the field's own instant (with optics blur each field's whole image is rendered
   and blurred, then its rows are taken); optional frame drops.

Several robots are composited one after the other, farthest from the camera's nadir first;
this is exact where their images do not overlap.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from wmrlab.sim_camera import kernels
from wmrlab.sim_camera.blur import exposure_times, interleaved_schedule, time_samples_needed
from wmrlab.sim_camera.errors import SceneError
from wmrlab.sim_camera.motion import PoseAt
from wmrlab.sim_camera.occluders import draw_occluders
from wmrlab.sim_camera.sampling import subsample_weights
from wmrlab.sim_camera.scene import RobotSpec, Scene, check_field_in_view, luminance
from wmrlab.sim_camera.sensor import (
    SensorSpec,
    add_noise,
    dv_roundtrip,
    jpeg_roundtrip,
    lighting_gain,
    psf_blur,
    psf_kernel_size,
)
from wmrlab.vision.camera import Camera
from wmrlab.vision.markers import MarkerSpec, marker_cells

__all__ = ["Frame", "RenderQuality", "Renderer", "RobotTruth", "floor_texture"]


@dataclass(frozen=True)
class RenderQuality:
    """Rendering accuracy settings.

    Parameters
    ----------
    supersampling : int
        Subsamples per pixel along each axis (4 -> 16 rays per edge pixel), 1..8.
    blur_step_px : float
        Largest image motion between consecutive time samples of the exposure, pixels. With
        ``T`` time samples each edge pixel takes ``ceil(n*n / T)`` rays per sample at
        positions that rotate through the ``n x n`` pattern (interleaved space-time
        sampling), so a moving edge is still sampled at about ``n*n`` (position, time) pairs.
    max_time_samples : int
        Upper bound on the number of time samples per exposure.
    local_blur : bool
        With an optics blur (``psf_sigma > 0``): blur only the robots' regions of each frame
        over the background blurred once (the blur is linear and the background static, so
        the image is the same up to float rounding); False blurs the whole image every frame.
        A speed setting (switched off by ``WMRLAB_SWITCH_OFF=local-blur`` in the CLI).
    """

    supersampling: int = 4
    blur_step_px: float = 0.5
    max_time_samples: int = 64
    local_blur: bool = True

    def __post_init__(self) -> None:
        s = self.supersampling
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or not 1 <= s <= 8:
            raise SceneError(f"supersampling = {s!r}, expected an integer 1..8")
        b = self.blur_step_px
        if isinstance(b, bool) or not isinstance(b, (int, float)) or not 0.01 <= b <= 4.0:
            raise SceneError(f"blur_step_px = {b!r}, expected a number in 0.01..4")
        m = self.max_time_samples
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or not 1 <= m <= 1024:
            raise SceneError(f"max_time_samples = {m!r}, expected an integer 1..1024")
        if not isinstance(self.local_blur, bool):
            raise SceneError(f"local_blur = {self.local_blur!r}, expected true or false")


@dataclass(frozen=True, eq=False)
class RobotTruth:
    """Ground truth of one robot in one frame.

    Attributes
    ----------
    id : int
        Robot id.
    pose : ndarray of shape (3,)
        True ``(x, y, theta)`` at the frame's exposure mid-time: metres, metres, radians.
    marker : MarkerSpec
        The robot's marker.
    corners_px : ndarray of shape (4, 2)
        True marker corners c0..c3 at the frame time, distorted pixels (OpenCV convention).
    visible : bool
        Whether all four corners lie inside the image (in front of the camera). Occlusion by
        other robots is not considered.
    field_poses : ndarray of shape (2, 3) or None
        Interlaced frames only: poses at the exposure mid-times of the (even-row, odd-row)
        fields, see :attr:`Frame.field_times`.
    field_corners_px : ndarray of shape (2, 4, 2) or None
        Interlaced frames only: corners at those instants.
    """

    id: int
    pose: np.ndarray
    marker: MarkerSpec
    corners_px: np.ndarray
    visible: bool
    field_poses: np.ndarray | None = None
    field_corners_px: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Frame:
    """One camera frame and its ground truth.

    Attributes
    ----------
    t : float
        Exposure mid-time, seconds (interlaced: the mean of the two field times).
    image : ndarray of shape (H, W) or (H, W, 3), uint8, or None
        The image; None when the frame was dropped.
    dropped : bool
        The frame was lost (never reaches the host).
    truth : tuple of RobotTruth
        One per robot, in scene order.
    field_times : tuple of float or None
        Interlaced frames: exposure mid-times of the (even-row, odd-row) fields, seconds.
    exposure : float
        Exposure time, seconds.
    time_samples : int
        Time samples used to integrate the exposure (per field).
    """

    t: float
    image: np.ndarray | None
    dropped: bool
    truth: tuple[RobotTruth, ...]
    field_times: tuple[float, float] | None
    exposure: float
    time_samples: int


def floor_texture(field_spec, texel: float = 0.004, n: int = 1024) -> np.ndarray:
    """The floor's periodic low-contrast multiplicative texture.

    Blotches (about 6 cm) plus fine grain (about 8 mm) from Gaussian-filtered white noise drawn
    from ``default_rng(field_spec.texture_seed)``, scaled to standard deviation
    ``texture_contrast`` about 1.

    Parameters
    ----------
    field_spec : FieldSpec
    texel : float
        Texel size, metres.
    n : int
        Texels per side (the texture tiles with period ``n * texel``).

    Returns
    -------
    ndarray of shape (n, n), float32
    """
    if field_spec.texture_contrast == 0.0:
        return np.ones((n, n), dtype=np.float32)
    rng = np.random.default_rng(field_spec.texture_seed)
    white = np.fft.rfft2(rng.standard_normal((n, n)))
    k = np.fft.fftfreq(n)[:, None] ** 2 + np.fft.rfftfreq(n)[None, :] ** 2
    out = np.zeros((n, n))
    for sigma_m, weight in ((0.06, 0.8), (0.008, 0.45)):
        s = sigma_m / texel
        layer = np.fft.irfft2(white * np.exp(-2.0 * (np.pi * s) ** 2 * k), s=(n, n))
        out += weight * layer / layer.std()
    out /= out.std()
    return (1.0 + field_spec.texture_contrast * out).astype(np.float32)


def _corner_rays(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Rays at the pixel corners as floor point ``A`` and slope ``G``, each (H+1, W+1, 2)."""
    H, W = camera.height, camera.width
    v, u = np.meshgrid(np.arange(H + 1) - 0.5, np.arange(W + 1) - 0.5, indexing="ij")
    d = camera.rays_in_field(np.stack([u.ravel(), v.ravel()], axis=1))
    c = camera.centre_in_field()
    if not np.all(np.isfinite(d)) or np.any(d[:, 2] >= -1e-9):
        raise SceneError(
            "camera sees at or above the horizon somewhere in its image; the renderer needs "
            "every pixel to look down at the floor"
        )
    G = d[:, :2] / d[:, 2:3]
    A = c[:2] - G * c[2]
    return (
        np.ascontiguousarray(A.reshape(H + 1, W + 1, 2)),
        np.ascontiguousarray(G.reshape(H + 1, W + 1, 2)),
    )


def _colour_rows(colours: list, channels: int) -> np.ndarray:
    if channels == 1:
        return np.array([[luminance(c)] for c in colours], dtype=np.float32)
    return np.array(colours, dtype=np.float32)


@dataclass(frozen=True, eq=False)
class _RobotModel:
    spec: RobotSpec
    geo: tuple  # kernels.GEO_SIZE floats, see kernels.robot_geometry
    mask: tuple  # marker cells as two uint64 bit masks
    ncell: int
    colours: np.ndarray  # (9, C) float32, rows kernels.ROBOT_*
    hull: np.ndarray  # (24, 3) robot frame


def _cells_stack(markers: list[MarkerSpec]) -> tuple[np.ndarray, np.ndarray]:
    """Cells of several markers padded to one array: (m, n_max, n_max) uint8 and (m,) sizes."""
    cells = [marker_cells(m.dictionary, m.id) for m in markers]
    n_max = max((c.shape[0] for c in cells), default=1)
    out = np.ones((max(len(cells), 1), n_max, n_max), dtype=np.uint8)
    ns = np.ones(max(len(cells), 1), dtype=np.int64)
    for i, c in enumerate(cells):
        out[i, : c.shape[0], : c.shape[1]] = c
        ns[i] = c.shape[0]
    return out, ns


def _cell_mask(cells: np.ndarray) -> tuple[np.uint64, np.uint64]:
    """Cells (n, n), 1 = white, as a 128-bit mask (bit ``row * n + col``) in two words."""
    bits = cells.astype(bool).ravel()
    if bits.size > 128:
        raise SceneError(f"marker with {cells.shape[0]} x {cells.shape[1]} cells: at most 11 x 11")
    value = sum(1 << k for k, b in enumerate(bits) if b)
    return np.uint64(value & (2**64 - 1)), np.uint64(value >> 64)


class Renderer:
    """Renders frames of a scene through a camera and sensor, with ground truth.

    Parameters
    ----------
    camera : Camera
    scene : Scene
    sensor : SensorSpec
    quality : RenderQuality

    Raises
    ------
    SceneError
        If the field or a floor marker is not in view, the exposure is longer than the frame
        (or field) period, or any part of the image looks above the horizon.

    Notes
    -----
    Construction renders and caches the static background (on first use); each
    :meth:`render` then draws only the robots' regions and adds noise. The renderer holds no
    random state: every frame's randomness comes from the generator passed to :meth:`render`.
    """

    def __init__(
        self,
        camera: Camera,
        scene: Scene | None = None,
        sensor: SensorSpec | None = None,
        quality: RenderQuality | None = None,
    ) -> None:
        scene = Scene() if scene is None else scene
        sensor = SensorSpec() if sensor is None else sensor
        quality = RenderQuality() if quality is None else quality
        for name, obj, cls in (
            ("camera", camera, Camera),
            ("scene", scene, Scene),
            ("sensor", sensor, SensorSpec),
            ("quality", quality, RenderQuality),
        ):
            if not isinstance(obj, cls):
                raise SceneError(f"{name} must be a {cls.__name__}, got {type(obj).__name__}")
        period = 1.0 / camera.fps / (2.0 if sensor.interlaced else 1.0)
        if sensor.exposure > period + 1e-12:
            raise SceneError(
                f"sensor exposure = {sensor.exposure} s is longer than the "
                f"{'field' if sensor.interlaced else 'frame'} period {period:.6f} s at "
                f"{camera.fps} fps"
            )
        check_field_in_view(camera, scene)
        self.camera = camera
        self.scene = scene
        self.sensor = sensor
        self.quality = quality
        self._A, self._G = _corner_rays(camera)
        self._ss_w = subsample_weights(quality.supersampling)
        self._gain = lighting_gain(
            camera.width, camera.height, (camera.K[0, 2], camera.K[1, 2]), sensor
        )
        self._gain.setflags(write=False)
        self._robots = tuple(self._robot_model(r) for r in scene.robots)

    def __setstate__(self, state):
        """Unpickled (in the loop's render process): pickling drops the read-only flag of the
        gain, which numba types as a distinct argument, so the kernels compiled (and cached)
        for the renderer as built would be compiled a second time."""
        self.__dict__.update(state)
        self._gain.setflags(write=False)

    # ------------------------------------------------------------------ setup

    @functools.cached_property
    def _background(self) -> np.ndarray:
        """The lit background, rendered on first use (lighting applied once). A renderer built
        in one process and rendered with in another (the loop's render process) neither
        compiles nor renders it, nor pickles it, in the first."""
        background = self._render_background() * self._gain[:, :, None]
        background.setflags(write=False)
        return background

    def _render_background(self) -> np.ndarray:
        f = self.scene.field
        C = self.sensor.channels
        fparams = np.array(
            [f.length / 2, f.width / 2, f.line_width, f.centre_circle_radius, f.boundary_width]
        )
        surface = {
            kernels.FLOOR_FIELD: f.floor_colour,
            kernels.FLOOR_LINE: f.line_colour,
            kernels.FLOOR_BOUNDARY: f.boundary_colour,
            kernels.FLOOR_SURROUND: f.surround_colour,
            kernels.FLOOR_PAPER: f.marker_paper_colour,
            kernels.FLOOR_INK: f.marker_ink_colour,
        }
        colours = _colour_rows([surface[k] for k in range(len(kernels.FLOOR_MATERIALS))], C).astype(
            np.float64
        )
        texel = 0.004
        tex = floor_texture(f, texel)
        tparams = np.array([1.0 / texel])
        fms = self.scene.floor_markers
        fm = np.zeros((len(fms), 6))
        for i, m in enumerate(fms):
            fm[i] = [m.x, m.y, math.cos(m.yaw), math.sin(m.yaw), m.size, m.size / 2 + m.margin]
        cells, ns = _cells_stack([m.spec for m in fms])
        img = np.empty((self.camera.height, self.camera.width, C), dtype=np.float32)
        kernels.render_floor(
            self._A, self._ss_w, fparams, colours, tex, tparams, fm, cells, ns, img
        )
        return img

    def _robot_model(self, spec: RobotSpec) -> _RobotModel:
        a = spec.appearance
        m = spec.marker
        surface = {
            kernels.ROBOT_NONE: (0.0, 0.0, 0.0),  # unused: the background shows there
            kernels.ROBOT_INK: a.ink_colour,
            kernels.ROBOT_PAPER: a.paper_colour,
            kernels.ROBOT_PLATE: a.plate_colour,
            kernels.ROBOT_SIDE: a.side_colour,
            kernels.ROBOT_LEFT_WHEEL_TOP: a.wheel_colour,
            kernels.ROBOT_LEFT_WHEEL_SIDE: a.wheel_colour,
            kernels.ROBOT_RIGHT_WHEEL_TOP: a.wheel_colour,
            kernels.ROBOT_RIGHT_WHEEL_SIDE: a.wheel_colour,
        }
        colours = _colour_rows(
            [surface[k] for k in range(len(kernels.ROBOT_MATERIALS))], self.sensor.channels
        )
        marker = (m.offset[0], m.offset[1], m.size, m.size / 2 + a.paper_margin)
        cells = m.cells()
        return _RobotModel(
            spec=spec,
            geo=kernels.robot_geometry(spec.boxes(), marker),
            mask=_cell_mask(cells),
            ncell=int(cells.shape[0]),
            colours=colours,
            hull=spec.hull_points(),
        )

    def with_robots(self, robots: tuple[RobotSpec, ...]) -> Renderer:
        """A renderer of the same field, camera and sensor with other robots.

        Shares the cached background (no re-render), so swapping robots (another marker,
        other occluders) per frame is cheap.

        Parameters
        ----------
        robots : tuple of RobotSpec

        Returns
        -------
        Renderer
        """
        scene = Scene(self.scene.field, self.scene.floor_markers, tuple(robots))
        out = object.__new__(Renderer)
        out.__dict__.update(self.__dict__)
        out.__dict__["_background"] = self._background  # rendered once (here if not yet)
        out.scene = scene
        out._robots = tuple(self._robot_model(r) for r in scene.robots)
        return out

    # ------------------------------------------------------------------ accessors

    @property
    def background(self) -> np.ndarray:
        """Noise-free lit static background, (H, W, C) float32 DN (read-only)."""
        return self._background

    @property
    def gain(self) -> np.ndarray:
        """Lighting / vignetting gain, (H, W) float32 (read-only)."""
        return self._gain

    # ------------------------------------------------------------------ geometry helpers

    def _hull_px(self, model: _RobotModel, poses: np.ndarray) -> np.ndarray:
        """Projected hull of a robot at poses (T, 3) -> (T * 24, 2) pixels."""
        c = np.cos(poses[:, 2])[:, None]
        s = np.sin(poses[:, 2])[:, None]
        h = model.hull
        X = poses[:, 0:1] + c * h[:, 0] - s * h[:, 1]
        Y = poses[:, 1:2] + s * h[:, 0] + c * h[:, 1]
        Z = np.broadcast_to(h[:, 2], X.shape)
        pts = np.stack([X, Y, Z], axis=-1).reshape(-1, 3)
        return self.camera.project(pts)

    def _call_pose_at(self, pose_at: PoseAt, times: np.ndarray) -> np.ndarray:
        n = len(self.scene.robots)
        try:
            p = np.asarray(pose_at(times), dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise SceneError(f"pose_at failed for times {times.tolist()}: {exc}") from exc
        if p.shape != (times.shape[0], n, 3):
            raise SceneError(
                f"pose_at must return shape ({times.shape[0]}, {n}, 3) for {times.shape[0]} "
                f"times and {n} robots, got {p.shape}"
            )
        if not np.all(np.isfinite(p)):
            raise SceneError("pose_at returned non-finite poses")
        return p

    def _corners_px(self, spec: RobotSpec, pose: np.ndarray) -> np.ndarray:
        return self.camera.project(spec.marker.corners_in_field(pose))

    def _visible(self, corners: np.ndarray) -> bool:
        W, H = self.camera.width, self.camera.height
        u, v = corners[:, 0], corners[:, 1]
        return bool(
            np.all(np.isfinite(corners))
            and np.all((u >= -0.5) & (u <= W - 0.5) & (v >= -0.5) & (v <= H - 0.5))
        )

    # ------------------------------------------------------------------ rendering

    def _plan(self, t_mid: float, pose_at: PoseAt):
        """Sample instants and poses for one frame."""
        if isinstance(t_mid, bool) or not isinstance(t_mid, (int, float, np.floating)):
            raise SceneError(f"frame time t_mid must be a number, got {t_mid!r}")
        t_mid = float(t_mid)
        if not math.isfinite(t_mid):
            raise SceneError(f"frame time t_mid = {t_mid} must be finite")
        sensor, q = self.sensor, self.quality
        e = sensor.exposure
        offsets = sensor.field_offsets(self.camera.fps)
        field_t = [t_mid + o for o in (offsets if sensor.interlaced else offsets[:1])]
        n_robots = len(self._robots)
        n_t = 1
        if e > 0.0 and n_robots:
            probe = np.array([t for tf in field_t for t in (tf - e / 2, tf, tf + e / 2)])
            pp = self._call_pose_at(pose_at, probe)
            disp = 0.0
            for r, model in enumerate(self._robots):
                for f in range(len(field_t)):
                    px = self._hull_px(model, pp[3 * f : 3 * f + 3, r]).reshape(3, -1, 2)
                    d = np.linalg.norm(px[1] - px[0], axis=1) + np.linalg.norm(
                        px[2] - px[1], axis=1
                    )
                    if np.any(np.isfinite(d)):
                        disp = max(disp, float(np.nanmax(d)))
            n_t = time_samples_needed(disp, q.blur_step_px, q.max_time_samples)
        n_t, per_t = interleaved_schedule(n_t, self._ss_w.shape[0], q.max_time_samples)
        samples = [exposure_times(tf, e, n_t) for tf in field_t]
        times = np.concatenate([[t_mid], field_t, *samples])
        poses = self._call_pose_at(pose_at, times) if n_robots else np.zeros((times.size, 0, 3))
        return t_mid, field_t, (n_t, per_t), poses

    def _truth(self, t_mid, field_t, poses) -> tuple[RobotTruth, ...]:
        out = []
        interlaced = self.sensor.interlaced
        for r, model in enumerate(self._robots):
            pose = poses[0, r].copy()
            corners = self._corners_px(model.spec, pose)
            fp = fc = None
            if interlaced:
                fp = poses[1:3, r].copy()
                fc = np.stack([self._corners_px(model.spec, p) for p in fp])
            out.append(
                RobotTruth(
                    id=model.spec.id,
                    pose=pose,
                    marker=model.spec.marker,
                    corners_px=corners,
                    visible=self._visible(corners),
                    field_poses=fp,
                    field_corners_px=fc,
                )
            )
        return tuple(out)

    def _optical_image(self, field_t, schedule, poses: np.ndarray) -> np.ndarray:
        """The lit image of the scene with the optics blur, before the sensor samples it.

        Interlaced with blur: each field's whole image is rendered at its own instants and
        blurred (the lens blurs the scene, not the field's rows), then its rows are taken.
        With :attr:`RenderQuality.local_blur` only the regions the robots were drawn into are
        rendered and blurred, over the background blurred once."""
        sigma = self.sensor.psf_sigma
        if sigma > 0.0 and self.quality.local_blur:
            return self._optical_image_local(field_t, schedule, poses)
        if sigma > 0.0 and len(field_t) == 2:
            out = np.empty_like(self._background)
            for f in range(2):
                image = self._background.copy()
                self._draw_robots(image, field_t, schedule, poses, fields=(f,))
                out[f::2] = psf_blur(image, sigma)[f::2]  # field 0 = even rows
            return out
        signal = self._background.copy()
        self._draw_robots(signal, field_t, schedule, poses)
        return psf_blur(signal, sigma)

    @functools.cached_property
    def _blurred_background(self) -> np.ndarray:
        background = psf_blur(self._background, self.sensor.psf_sigma)
        background.setflags(write=False)
        return background

    def _optical_image_local(self, field_t, schedule, poses: np.ndarray) -> np.ndarray:
        """:meth:`_optical_image` blurring only around what the robots changed.

        Outside a drawn box dilated by the kernel's radius ``k`` the blurred image is the
        blurred background. Inside it, the blur needs the image up to ``k`` further: each box
        is blurred from a window dilated by ``2 k`` (clipped at the image's edges, where the
        window's mirrored border is the image's), of which the part dilated by ``k`` is
        kept."""
        sigma = self.sensor.psf_sigma
        k = (psf_kernel_size(sigma) - 1) // 2
        H, W = self.camera.height, self.camera.width
        out = self._blurred_background.copy()
        scratch = self._background.copy()
        fields = [(f,) for f in range(len(field_t))] if len(field_t) == 2 else [None]
        for f, drawn in enumerate(fields):
            boxes = self._draw_robots(scratch, field_t, schedule, poses, fields=drawn)
            step = 2 if drawn is not None else 1
            for r0, r1, c0, c1 in boxes:
                wr0, wr1 = max(0, r0 - 2 * k), min(H, r1 + 2 * k)
                wc0, wc1 = max(0, c0 - 2 * k), min(W, c1 + 2 * k)
                blurred = psf_blur(scratch[wr0:wr1, wc0:wc1], sigma)
                ir0, ir1 = max(0, r0 - k), min(H, r1 + k)
                ic0, ic1 = max(0, c0 - k), min(W, c1 + k)
                if step == 2 and ir0 % 2 != f:  # this field's rows only (field 0 = even rows)
                    ir0 += 1
                out[ir0:ir1:step, ic0:ic1] = blurred[
                    ir0 - wr0 : ir1 - wr0 : step, ic0 - wc0 : ic1 - wc0
                ]
            for r0, r1, c0, c1 in boxes:
                scratch[r0:r1, c0:c1] = self._background[r0:r1, c0:c1]
        return out

    def _draw_robots(
        self, signal: np.ndarray, field_t, schedule, poses: np.ndarray, fields=None
    ) -> list[tuple[int, int, int, int]]:
        """Draw the robots into ``signal``: every field into its own rows, or only the fields
        in ``fields`` into every row. Returns the ``(r0, r1, c0, c1)`` boxes drawn into."""
        boxes = []
        W, H = self.camera.width, self.camera.height
        n_t, per_t = schedule
        n_fields = len(field_t)
        first = 1 + n_fields
        centre = self.camera.centre_in_field()[:2]
        order = sorted(
            range(len(self._robots)),
            key=lambda r: -float(np.hypot(*(poses[0, r, :2] - centre))),
        )
        for r in order:
            model = self._robots[r]
            for f in range(n_fields) if fields is None else fields:
                p = poses[first + f * n_t : first + (f + 1) * n_t, r]
                px = self._hull_px(model, p)
                px = px[np.all(np.isfinite(px), axis=1)]
                if px.size == 0:
                    continue
                margin = 2
                c0 = max(0, int(math.floor(px[:, 0].min() + 0.5)) - margin)
                c1 = min(W, int(math.ceil(px[:, 0].max() + 0.5)) + margin)
                r0 = max(0, int(math.floor(px[:, 1].min() + 0.5)) - margin)
                r1 = min(H, int(math.ceil(px[:, 1].max() + 0.5)) + margin)
                if c1 <= c0 or r1 <= r0:
                    continue
                pz = np.stack([p[:, 0], p[:, 1], np.cos(p[:, 2]), np.sin(p[:, 2])], axis=1)
                parity = -1
                if n_fields == 2 and fields is None:
                    parity = f  # field 0 = even rows, field 1 = odd rows
                kernels.render_robot_patch(
                    self._A,
                    self._G,
                    r0,
                    r1,
                    c0,
                    c1,
                    parity,
                    np.ascontiguousarray(pz),
                    model.geo,
                    model.mask[0],
                    model.mask[1],
                    model.ncell,
                    model.colours,
                    self._ss_w,
                    per_t,
                    self._gain,
                    signal,
                )
                boxes.append((r0, r1, c0, c1))
                box = draw_occluders(
                    signal,
                    model.spec.occluders,
                    model.spec.marker.height,
                    p,
                    self.camera,
                    self._gain,
                    parity,
                )
                if box is not None:
                    boxes.append(box)
        return boxes

    def render_signal(self, t_mid: float, pose_at: PoseAt) -> tuple[np.ndarray, Frame]:
        """The noise-free, lit image before quantisation, and the frame's ground truth.

        Parameters
        ----------
        t_mid : float
            Exposure mid-time, seconds.
        pose_at : PoseAt
            ``pose_at(times (T,)) -> (T, n_robots, 3)`` true poses.

        Returns
        -------
        signal : ndarray of shape (H, W, C), float32
            ``gain * clean`` in DN (not clipped or rounded).
        frame : Frame
            With ``image=None`` and ``dropped=False``; its truth and times.
        """
        t_mid, field_t, schedule, poses = self._plan(t_mid, pose_at)
        signal = self._optical_image(field_t, schedule, poses)
        return signal, self._frame(t_mid, field_t, schedule[0], poses, None, False)

    def _frame(self, t_mid, field_t, n_t, poses, image, dropped) -> Frame:
        return Frame(
            t=t_mid,
            image=image,
            dropped=dropped,
            truth=self._truth(t_mid, field_t, poses),
            field_times=(field_t[0], field_t[1]) if len(field_t) == 2 else None,
            exposure=self.sensor.exposure,
            time_samples=n_t,
        )

    def render(self, t_mid: float, pose_at: PoseAt, rng: np.random.Generator) -> Frame:
        """Render one frame of the true scene.

        Parameters
        ----------
        t_mid : float
            Exposure mid-time, seconds (the frame's timestamp).
        pose_at : PoseAt
            ``pose_at(times (T,)) -> (T, n_robots, 3)``: true ``(x, y, theta)`` of every robot
            at any instants (called for instants inside the exposure window(s)).
        rng : numpy.random.Generator
            Source of all randomness of this frame (drop decision, noise). Same generator
            state, same image bytes.

        Returns
        -------
        Frame
            Image (None if dropped) and ground truth at ``t_mid``.
        """
        if not isinstance(rng, np.random.Generator):
            raise SceneError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        sensor = self.sensor
        # Always drawn, so the stream consumption does not depend on drop_probability.
        dropped = bool(rng.random() < sensor.drop_probability)
        t_mid, field_t, schedule, poses = self._plan(t_mid, pose_at)
        n_t = schedule[0]
        if dropped:
            return self._frame(t_mid, field_t, n_t, poses, None, True)
        signal = self._optical_image(field_t, schedule, poses)
        out = np.empty(signal.shape, dtype=np.uint8)
        if sensor.noisy:
            add_noise(signal, rng, sensor, out)
        else:
            kernels.quantize(signal, out)
        image = out[:, :, 0] if out.shape[2] == 1 else out
        if sensor.compression == "dv":
            image = dv_roundtrip(image)
        if sensor.jpeg_quality is not None:
            image = jpeg_roundtrip(image, sensor.jpeg_quality)
        return self._frame(t_mid, field_t, n_t, poses, image, False)
