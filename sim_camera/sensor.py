"""The image sensor and what happens to the image after the lens: optics blur, exposure,
lighting, noise, 8-bit quantisation, interlacing, DV or JPEG compression, dropped frames.

Named sensor models (:data:`SENSOR_MODELS`): ``"clean"`` (the class defaults: a nearly ideal
sensor) and ``"dv-camcorder"`` (a DV-era consumer CCD camcorder, the default of the ``field-*``
scenarios; docs/camera.md gives the published figures its values come from). A field left
unset (None) takes the model's value, so ``SensorSpec(model="dv-camcorder", read_noise=3.0)``
is the camcorder with more read noise.

Noise model (per pixel and colour channel, in 8-bit digital numbers DN)::

    s     = gain(u, v) * clean(u, v)                  lit, noise-free signal
    var   = read_noise**2 + shot_noise_gain * s       read noise + Poisson shot noise
    image = clip(round(s + sqrt(var) * z), 0, 255)    z ~ N(0, 1), independent per sample

``shot_noise_gain`` is the variance of the shot noise per DN of signal (the conversion gain in
DN per photo-electron). After rounding, the variance of ``image - s`` is ``var + 1/12`` for a
continuous ``s`` (the quantisation noise), as with a real 8-bit sensor.

The normal deviates ``z`` are drawn from the caller's ``numpy.random.Generator`` as 16-bit
uniform integers (``rng.bit_generator.random_raw``, four per 64-bit word), each mapped to a
standard-normal quantile through two tables (:func:`normal_quantile_table`, rescaled to unit
variance): a sample's integer ``k`` picks one of 65536 equiprobable bins, ``z = Phi^-1((k +
1/2) / 65536)``; in the two outermost bins (``|z|`` beyond 4.17, about 11 samples of a 720 x 480
frame) a second integer ``j``, drawn after the frame's first ones in the order of the samples,
picks one of 65536 equiprobable sub-bins, ``z = -+Phi^-1((j + 1/2) / 2^32)``
(:func:`add_noise`). ``z`` is then a discrete
variable whose distribution function is within 7.9e-6 (half a bin, after the rescaling) of the
normal one, ``Phi``, everywhere, and within 4.6e-10 beyond 4.17 sigma: the chance of ``|z|``
beyond 4.5 sigma is 6.7954e-6 (normal: 6.7953e-6), beyond 5 sigma 5.732e-7 (5.733e-7), beyond
6 sigma 1.9e-9 (2.0e-9); no value lies beyond 6.34 sigma (a normal variable lands there with
probability 2.3e-10). ``tests/sim_camera/test_sensor.py`` checks these bounds on the tables,
and the tails of the noise drawn. It costs a fraction of ``rng.standard_normal`` on a full
frame (``benchmarks/render.py``); no other random number generator is touched.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from statistics import NormalDist

import cv2
import numpy as np

from wmrlab.checks import check_number
from wmrlab.sim_camera.errors import SceneError

__all__ = [
    "COMPRESSIONS",
    "DV_JPEG_QUALITY",
    "DV_LUMA_BITS_PER_PIXEL",
    "FIELD_ORDERS",
    "OUTPUTS",
    "SENSOR_MODELS",
    "SensorSpec",
    "dv_roundtrip",
    "psf_blur",
    "psf_kernel_size",
    "psf_kernel",
    "jpeg_roundtrip",
    "lighting_gain",
    "add_noise",
    "normal_deviates",
    "normal_quantile_table",
    "uniform_u16",
]

OUTPUTS = ("gray", "bgr")
#: ``bottom_first``: odd rows (0-based) are exposed first, as NTSC DV; ``top_first``: even rows.
FIELD_ORDERS = ("bottom_first", "top_first")
#: ``none``: no compression; ``dv``: DV-like intra-frame 8x8 DCT coding at DV's rate
#: (:func:`dv_roundtrip`).
COMPRESSIONS = ("none", "dv")

#: Bits of coded luma per pixel in 25 Mbit/s DV (IEC 61834, SMPTE 314M, NTSC 4:1:1): a frame is
#: 1350 macroblocks of 32 x 8 luma pixels (plus two 8 x 8 chroma blocks), each given a fixed
#: 77-byte video DIF block of which 4 x 14 bytes hold the four luma blocks' coefficients:
#: 56 * 8 / 256 = 1.75 bits per pixel (8 bits per sample before coding: 4.6:1 for luma; all
#: 76 coefficient bytes over the 1.5 samples per pixel of 4:1:1 give DV's nominal 5:1).
DV_LUMA_BITS_PER_PIXEL = 56 * 8 / 256
#: JPEG quality whose 8x8 DCT quantisation codes a ``dv-camcorder`` frame of the field
#: scenarios' camera at :data:`DV_LUMA_BITS_PER_PIXEL` (docs/camera.md gives the measurement;
#: ``tests/sim_camera/test_sensor_dv.py`` fails if the rate leaves 1.75 +- 15 %).
DV_JPEG_QUALITY = 94

#: The named sensor models: every field's value (``SensorSpec(model=NAME)``). ``clean`` is the
#: class's historical defaults; ``dv-camcorder`` a DV-era consumer CCD camcorder under indoor
#: lighting (docs/camera.md, "Sensor models", gives the figures and sources).
SENSOR_MODELS: dict[str, dict] = {
    "clean": {
        "exposure": 1.0 / 60.0,
        "read_noise": 1.5,
        "shot_noise_gain": 0.05,
        "vignetting": 0.0,
        "lighting_gradient": (0.0, 0.0),
        "jpeg_quality": None,
        "interlaced": False,
        "field_order": "bottom_first",
        "drop_probability": 0.0,
        "output": "gray",
        "psf_sigma": 0.0,
        "compression": "none",
    },
    "dv-camcorder": {
        # 1/60 s: the automatic shutter of an NTSC camcorder indoors (one field period).
        "exposure": 1.0 / 60.0,
        # 15 e- read noise and 8000 e- at white (219 DN) at +6 dB AGC gain: 18.3 e-/DN.
        "read_noise": 0.8,
        "shot_noise_gain": 0.055,
        # A consumer zoom at its wide end, wide open: about 30 % less light in the corners;
        # overhead lamps a little uneven over the 3 m x 2.5 m field.
        "vignetting": 0.3,
        "lighting_gradient": (0.1, -0.08),
        "jpeg_quality": None,
        "interlaced": True,
        "field_order": "bottom_first",
        "drop_probability": 0.0,
        "output": "gray",
        # Birefringent optical low-pass filter (1 px split, sigma 0.5 px) and lens (0.35 px).
        "psf_sigma": 0.6,
        "compression": "dv",
    },
}


def _num(what: str, value: object, lo: float, hi: float | None = None) -> float:
    return float(check_number(value, f"sensor {what}", low=lo, high=hi, error=SceneError))


#: Largest optics blur accepted, pixels (standard deviation).
MAX_PSF_SIGMA = 5.0


@dataclass(frozen=True)
class SensorSpec:
    """Sensor and video-chain settings.

    Every field but ``model`` defaults to None: the value of the named ``model``
    (:data:`SENSOR_MODELS`), filled in on construction. The defaults below are the ``clean``
    model's.

    Parameters
    ----------
    exposure : float
        Exposure (shutter) time, seconds; each frame (or field) integrates the scene over
        ``[t - exposure/2, t + exposure/2]``. 0 for an instantaneous exposure. Default 1/60 s,
        a DV camcorder's usual indoor shutter.
    read_noise : float
        Read-noise standard deviation, DN.
    shot_noise_gain : float
        Shot-noise variance per DN of signal, DN (0.05: sigma = 2.5 DN at mid grey).
    vignetting : float
        Fraction of light lost at the image corners, radial falloff ``1 - v (r / r_corner)^2``
        about the principal point (0 = off).
    lighting_gradient : tuple of float
        Uneven lighting: fractional gain change from the image centre to the right edge and to
        the bottom edge (linear ramps; (0, 0) = even).
    jpeg_quality : int or None
        JPEG-compress every frame at this quality (1..100); None = off.
    interlaced : bool
        Build each frame from two fields exposed half a frame period apart (DV-like).
    field_order : str
        ``"bottom_first"`` (NTSC DV: odd rows first) or ``"top_first"``.
    drop_probability : float
        Probability that a frame is lost (returned with ``dropped=True`` and no image).
    output : str
        ``"gray"`` (H, W) or ``"bgr"`` (H, W, 3) uint8 images.
    psf_sigma : float
        Optics blur before sampling (lens and optical low-pass filter): the standard deviation
        of a Gaussian point-spread function, pixels (0 = off; :func:`psf_blur`). Interlaced
        frames blur each field's image before taking its rows.
    compression : str
        ``"none"`` or ``"dv"``: DV-like intra-frame DCT coding at DV's rate
        (:func:`dv_roundtrip`), before any ``jpeg_quality`` step.
    model : str
        The named model the unset fields come from: ``"clean"`` (default) or
        ``"dv-camcorder"``.
    """

    exposure: float = None  # type: ignore[assignment]
    read_noise: float = None  # type: ignore[assignment]
    shot_noise_gain: float = None  # type: ignore[assignment]
    vignetting: float = None  # type: ignore[assignment]
    lighting_gradient: tuple[float, float] = None  # type: ignore[assignment]
    jpeg_quality: int | None = None
    interlaced: bool = None  # type: ignore[assignment]
    field_order: str = None  # type: ignore[assignment]
    drop_probability: float = None  # type: ignore[assignment]
    output: str = None  # type: ignore[assignment]
    psf_sigma: float = None  # type: ignore[assignment]
    compression: str = None  # type: ignore[assignment]
    model: str = "clean"

    def __post_init__(self) -> None:
        if not isinstance(self.model, str) or self.model not in SENSOR_MODELS:
            raise SceneError(
                f"sensor model = {self.model!r}, expected one of {sorted(SENSOR_MODELS)}"
            )
        for key, value in SENSOR_MODELS[self.model].items():
            if getattr(self, key) is None:
                object.__setattr__(self, key, value)
        _num("exposure", self.exposure, 0.0, 1.0)
        _num("read_noise", self.read_noise, 0.0, 64.0)
        _num("shot_noise_gain", self.shot_noise_gain, 0.0, 16.0)
        _num("vignetting", self.vignetting, 0.0, 0.9)
        try:
            grad = tuple(float(g) for g in self.lighting_gradient)
        except (TypeError, ValueError) as exc:
            raise SceneError(
                f"sensor lighting_gradient must be two numbers, got {self.lighting_gradient!r}"
            ) from exc
        if len(grad) != 2 or not all(math.isfinite(g) and abs(g) <= 0.5 for g in grad):
            raise SceneError(
                f"sensor lighting_gradient = {self.lighting_gradient!r}, expected two numbers "
                "in -0.5..0.5"
            )
        object.__setattr__(self, "lighting_gradient", grad)
        if self.jpeg_quality is not None and (
            isinstance(self.jpeg_quality, bool)
            or not isinstance(self.jpeg_quality, (int, np.integer))
            or not 1 <= int(self.jpeg_quality) <= 100
        ):
            raise SceneError(
                f"sensor jpeg_quality = {self.jpeg_quality!r}, expected an integer 1..100 or None"
            )
        if not isinstance(self.interlaced, (bool, np.bool_)):
            raise SceneError(f"sensor interlaced must be true or false, got {self.interlaced!r}")
        if self.field_order not in FIELD_ORDERS:
            raise SceneError(
                f"sensor field_order = {self.field_order!r}, expected one of {FIELD_ORDERS}"
            )
        _num("drop_probability", self.drop_probability, 0.0, 1.0)
        if self.output not in OUTPUTS:
            raise SceneError(f"sensor output = {self.output!r}, expected one of {OUTPUTS}")
        _num("psf_sigma", self.psf_sigma, 0.0, MAX_PSF_SIGMA)
        if self.compression not in COMPRESSIONS:
            raise SceneError(
                f"sensor compression = {self.compression!r}, expected one of {COMPRESSIONS}"
            )

    @property
    def channels(self) -> int:
        """Colour channels of the output: 1 (gray) or 3 (BGR)."""
        return 1 if self.output == "gray" else 3

    @property
    def noisy(self) -> bool:
        """Whether any noise is added."""
        return self.read_noise > 0.0 or self.shot_noise_gain > 0.0

    def field_offsets(self, fps: float) -> tuple[float, float]:
        """Exposure mid-times of the (even-row, odd-row) fields relative to the frame time.

        The frame time is the mean of the two; the fields are half a frame period apart.
        Without interlacing both are 0.

        Parameters
        ----------
        fps : float
            Frame rate, frames per second.

        Returns
        -------
        tuple of float, seconds
        """
        if not self.interlaced:
            return (0.0, 0.0)
        dt = 0.25 / fps
        return (dt, -dt) if self.field_order == "bottom_first" else (-dt, dt)


#: Equiprobable bins of the first table, and sub-bins of each of its two outermost bins.
NORMAL_BINS = 65536


@functools.cache
def normal_quantile_table() -> np.ndarray:
    """The standard-normal quantiles of the noise (module docstring), unit variance.

    ``table[k]`` for ``1 <= k <= 65534`` is ``Phi^-1((k + 1/2) / 65536)``; ``table[65536 + j]``
    is ``Phi^-1((j + 1/2) / 2^32)``, the lower tail (negated for the upper one); both rescaled
    by one factor so that the variable has unit variance. ``table[0]`` and ``table[65535]``
    are unused.

    Returns
    -------
    ndarray of shape (131072,), float32 (read-only)
    """
    n = NORMAL_BINS
    k = np.arange(n, dtype=np.float64)
    # The standard library's quantile: the same as scipy's ndtri to the last float32 bit (a
    # test checks), without importing scipy.special, which costs more than these loops.
    inv_cdf = NormalDist().inv_cdf
    main = np.array([inv_cdf(p) for p in ((k + 0.5) / n).tolist()])
    tail = np.array([inv_cdf(p) for p in ((k + 0.5) / (float(n) * n)).tolist()])
    main[0], main[-1] = tail[-1], -tail[-1]  # unused
    # E[z^2]: the inner bins with probability 1/n each, the tail sub-bins 1/n^2 (two tails).
    var = (np.sum(main[1:-1] ** 2) + 2.0 * np.sum(tail**2) / n) / n
    out = (np.concatenate([main, tail]) / math.sqrt(var)).astype(np.float32)
    out.setflags(write=False)
    return out


def uniform_u16(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` independent uniform 16-bit integers from the generator's raw 64-bit stream.

    Returns
    -------
    ndarray of shape (n,), uint16
    """
    words = rng.bit_generator.random_raw((n + 3) // 4)
    return np.ascontiguousarray(words).view(np.uint16)[:n]


def add_noise(signal: np.ndarray, rng: np.random.Generator, sensor: SensorSpec, out) -> None:
    """``out = clip(round(signal + sqrt(var) z), 0, 255)`` (module docstring), ``z`` drawn from
    ``rng``: the bins of every sample first, then the sub-bins of the samples in the two
    outermost bins, in order.

    Parameters
    ----------
    signal : ndarray of shape (H, W, C), float32, C-contiguous
        Lit, noise-free image, DN.
    rng : numpy.random.Generator
    sensor : SensorSpec
    out : ndarray of shape (H, W, C), uint8, C-contiguous
    """
    from wmrlab.sim_camera import kernels

    table = normal_quantile_table()
    bins = uniform_u16(rng, signal.size)
    tail_at = np.empty(signal.size, np.intp)  # touched only where written: a few entries
    var, gain = sensor.read_noise**2, sensor.shot_noise_gain
    n_tail = kernels.quantize_with_noise(signal, bins, table, var, gain, out, tail_at)
    if n_tail:
        sub = uniform_u16(rng, n_tail)
        kernels.quantize_tails(signal, bins, sub, tail_at[:n_tail], table, var, gain, out)


def normal_deviates(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` standard-normal deviates drawn as :func:`add_noise` draws them (its reference,
    in numpy).

    Returns
    -------
    ndarray of shape (n,), float32
    """
    table = normal_quantile_table()
    k = uniform_u16(rng, n).astype(np.intp)
    z = table[k]
    tail = np.flatnonzero((k == 0) | (k == NORMAL_BINS - 1))
    j = uniform_u16(rng, tail.size).astype(np.intp)
    z[tail] = np.where(k[tail] == 0, 1.0, -1.0).astype(np.float32) * table[NORMAL_BINS + j]
    return z


def lighting_gain(
    width: int, height: int, principal_point: tuple[float, float], sensor: SensorSpec
) -> np.ndarray:
    """Multiplicative gain of vignetting and uneven lighting per pixel.

    Parameters
    ----------
    width, height : int
        Image size, pixels.
    principal_point : tuple of float
        ``(cx, cy)``, pixels: the centre of the vignetting.
    sensor : SensorSpec

    Returns
    -------
    ndarray of shape (height, width), float32
    """
    u = np.arange(width, dtype=np.float64)[None, :]
    v = np.arange(height, dtype=np.float64)[:, None]
    cx, cy = principal_point
    gain = np.ones((height, width))
    if sensor.vignetting > 0.0:
        corners = [
            (-0.5, -0.5),
            (width - 0.5, -0.5),
            (-0.5, height - 0.5),
            (width - 0.5, height - 0.5),
        ]
        r2_max = max((a - cx) ** 2 + (b - cy) ** 2 for a, b in corners)
        gain = gain * (1.0 - sensor.vignetting * ((u - cx) ** 2 + (v - cy) ** 2) / r2_max)
    gx, gy = sensor.lighting_gradient
    if gx or gy:
        uc, vc = (width - 1) / 2.0, (height - 1) / 2.0
        gain = gain * (1.0 + gx * (u - uc) / (width / 2.0) + gy * (v - vc) / (height / 2.0))
    return np.ascontiguousarray(gain, dtype=np.float32)


def jpeg_roundtrip(image: np.ndarray, quality: int) -> np.ndarray:
    """Compress and decompress an 8-bit image as JPEG, in memory.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, 3), uint8
    quality : int
        1..100.

    Returns
    -------
    ndarray, same shape and dtype
    """
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV always encodes uint8 images
        raise SceneError("JPEG encoding failed")
    flag = cv2.IMREAD_GRAYSCALE if image.ndim == 2 else cv2.IMREAD_COLOR
    return cv2.imdecode(buf, flag)


def psf_kernel(sigma: float) -> np.ndarray:
    """The sampled Gaussian point-spread function of :func:`psf_blur`, one axis.

    ``k[i] ~ exp(-i^2 / (2 s^2))`` for ``|i| <= ceil(4 sigma)``, normalised to sum 1, with ``s``
    chosen so that the kernel's variance is exactly ``sigma^2`` (sampling a narrow Gaussian at
    integers alone gives a smaller variance: 2.5 % less at 0.6 px).

    Parameters
    ----------
    sigma : float
        Standard deviation, pixels (> 0).

    Returns
    -------
    ndarray of shape (2 ceil(4 sigma) + 1,), float64
    """
    r = (psf_kernel_size(sigma) - 1) // 2
    i = np.arange(-r, r + 1, dtype=np.float64)

    def kernel(s: float) -> np.ndarray:
        k = np.exp(-(i**2) / (2.0 * s * s))
        return k / k.sum()

    lo, hi = 0.5 * sigma, 2.0 * sigma
    for _ in range(60):  # bisection on the variance, monotonic in s
        mid = 0.5 * (lo + hi)
        if float(np.sum(i**2 * kernel(mid))) < sigma * sigma:
            lo = mid
        else:
            hi = mid
    return kernel(0.5 * (lo + hi))


def psf_kernel_size(sigma: float) -> int:
    """Taps of :func:`psf_kernel` (odd): ``2 ceil(4 sigma) + 1``, at least 3."""
    return 2 * max(1, math.ceil(4.0 * sigma)) + 1


@functools.lru_cache(maxsize=8)
def _psf_kernel_f32(sigma: float) -> np.ndarray:
    k = psf_kernel(sigma).astype(np.float32)
    k.setflags(write=False)
    return k


def psf_blur(signal: np.ndarray, sigma: float) -> np.ndarray:
    """The optical image blurred by a Gaussian point-spread function (:func:`psf_kernel`),
    separable, mirrored at the image border.

    The renderer's pixels already integrate the scene over the pixel's area; this adds the
    lens and the optical low-pass filter, so a sharp step becomes ``Phi(x / sigma)`` sampled
    at the pixel centres, convolved with the pixel.

    Parameters
    ----------
    signal : ndarray of shape (H, W, C), float32
    sigma : float
        Standard deviation, pixels (0: returned unchanged).

    Returns
    -------
    ndarray of shape (H, W, C), float32, C-contiguous
    """
    if sigma <= 0.0:
        return signal
    k = _psf_kernel_f32(float(sigma))
    planes = [
        cv2.sepFilter2D(
            np.ascontiguousarray(signal[:, :, c]), cv2.CV_32F, k, k, borderType=cv2.BORDER_REFLECT
        )
        for c in range(signal.shape[2])
    ]
    return np.ascontiguousarray(np.stack(planes, axis=2))


def dv_roundtrip(image: np.ndarray, quality: int = DV_JPEG_QUALITY) -> np.ndarray:
    """DV-like intra-frame coding: 8x8 DCT blocks quantised at DV's rate, in memory.

    DV (IEC 61834, 25 Mbit/s) codes each frame on its own with an 8x8 DCT and adaptive
    quantisation to a fixed bit budget per frame; JPEG's baseline coder is the same transform
    and quantisation with a quality setting in place of the rate control. The quality
    :data:`DV_JPEG_QUALITY` gives the field scenarios' frames DV's
    :data:`DV_LUMA_BITS_PER_PIXEL` of luma (their content hardly changes from frame to frame,
    so one quality is DV's rate control for them). BGR images are coded with DV's NTSC chroma
    subsampling, 4:1:1.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, 3), uint8
    quality : int
        JPEG quality, 1..100.

    Returns
    -------
    ndarray, same shape and dtype
    """
    flags = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    if image.ndim == 3:
        flags += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_411]
    ok, buf = cv2.imencode(".jpg", image, flags)
    if not ok:  # pragma: no cover - OpenCV always encodes uint8 images
        raise SceneError("DV (JPEG) encoding failed")
    flag = cv2.IMREAD_GRAYSCALE if image.ndim == 2 else cv2.IMREAD_COLOR
    return cv2.imdecode(buf, flag)
