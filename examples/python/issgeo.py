"""ctypes bindings of libissgeo (the C API in include/issgeo.h) for Python.

No dependency beyond the standard library, so a QGIS plugin can ship this
file next to ``libissgeo.so`` and ``import issgeo``.

The library is looked for, in order:
  1. the file named by the environment variable ``ISSGEO_LIB``;
  2. ``libissgeo.so`` next to this module;
  3. the cargo target directory of the repository this file lives in
     (``$CARGO_TARGET_DIR/release``, the ``target-dir`` of
     ``.cargo/config.toml``, ``target/release``);
  4. the system loader (``ldconfig``, ``LD_LIBRARY_PATH``), e.g. after
     ``make install``.

Conventions are the C API's: degrees for latitudes, longitudes and angles,
metres, seconds, millimetres for focal lengths and sensors, UNIX seconds
(UTC) for instants; pixel (0, 0) is the top-left corner of the top-left
pixel, pixel centres are at +0.5. A failing call raises :class:`IssgeoError`
with the status code and the library's message. Handles (:class:`Ephemeris`,
:class:`Camera`, :class:`Texture`, :class:`Tps`) are freed by ``close()``, by
leaving a ``with`` block, or when garbage-collected.
"""

import array
import ctypes
import ctypes.util
import datetime as _dt
import enum
import os
import re

__all__ = [
    "IssgeoError",
    "Status",
    "Intrinsics",
    "IssState",
    "Pointing",
    "Gcp",
    "Ephemeris",
    "Camera",
    "Texture",
    "Tps",
    "photo_intrinsics",
    "render_gray8",
    "version",
    "status_string",
    "set_thread_count",
    "library_path",
    "MODE_NORTH",
    "MODE_FORWARD",
    "EARTH_WGS84",
    "EARTH_SPHERE",
    "TPS_MAX_GCPS",
]

MODE_NORTH = 0
MODE_FORWARD = 1
EARTH_WGS84 = 0
EARTH_SPHERE = 1
TPS_MAX_GCPS = 20000


class Status(enum.IntEnum):
    """Status codes of the C API (values fixed forever, see IssgeoStatus)."""

    OK = 0
    ERR_NULL_POINTER = 1
    ERR_INVALID_ARGUMENT = 2
    ERR_UTF8 = 3
    ERR_BUFFER_TOO_SMALL = 4
    ERR_IO = 5
    ERR_DECODE = 6
    ERR_NO_DATA = 7
    ERR_LIMITS = 8
    ERR_GDAL = 9
    ERR_MODEL = 10
    ERR_CANCELLED = 11
    ERR_PANIC = 12


class IssgeoError(Exception):
    """A failed libissgeo call: ``status`` (a :class:`Status` when known, else
    the raw int) and ``message`` (the library's thread-local last error)."""

    def __init__(self, status, message):
        try:
            status = Status(status)
        except ValueError:
            pass
        self.status = status
        self.message = message
        name = f"ISSGEO_{status.name}" if isinstance(status, Status) else f"unknown status {status}"
        super().__init__(f"{name}: {message}")


# --- C types -------------------------------------------------------------


class Intrinsics(ctypes.Structure):
    """IssgeoIntrinsics: image size (px), focal length and sensor (mm), k1."""

    _fields_ = [
        ("width_px", ctypes.c_uint32),
        ("height_px", ctypes.c_uint32),
        ("focal_mm", ctypes.c_double),
        ("sensor_width_mm", ctypes.c_double),
        ("sensor_height_mm", ctypes.c_double),
        ("k1", ctypes.c_double),
    ]


class IssState(ctypes.Structure):
    """IssgeoIssState: the ISS at one instant (ECEF metres, degrees, metres)."""

    _fields_ = [
        ("unix_time_s", ctypes.c_double),
        ("tle_epoch_unix_s", ctypes.c_double),
        ("epoch_gap_s", ctypes.c_double),
        ("pos_ecef_m", ctypes.c_double * 3),
        ("vel_ecef_m_s", ctypes.c_double * 3),
        ("subpoint_lat_deg", ctypes.c_double),
        ("subpoint_lon_deg", ctypes.c_double),
        ("altitude_m", ctypes.c_double),
    ]


class Pointing(ctypes.Structure):
    """IssgeoPointing: yaw, pitch (off-nadir), roll in degrees and a mode
    (:data:`MODE_NORTH` or :data:`MODE_FORWARD`)."""

    _fields_ = [
        ("yaw_deg", ctypes.c_double),
        ("pitch_deg", ctypes.c_double),
        ("roll_deg", ctypes.c_double),
        ("mode", ctypes.c_int32),
    ]


class Gcp(ctypes.Structure):
    """IssgeoGcp, shaped like GDAL's GDAL_GCP: pixel/line in the photo,
    x = longitude, y = latitude (degrees), z = height (m)."""

    _fields_ = [
        ("id", ctypes.c_int64),
        ("pixel", ctypes.c_double),
        ("line", ctypes.c_double),
        ("x", ctypes.c_double),
        ("y", ctypes.c_double),
        ("z", ctypes.c_double),
    ]


class RunSummary(ctypes.Structure):
    """Frame counts after :func:`run_pipeline` (IssgeoRunSummary)."""

    _fields_ = [
        ("frames", ctypes.c_uint32),
        ("ok", ctypes.c_uint32),
        ("low_confidence", ctypes.c_uint32),
        ("rejected", ctypes.c_uint32),
        ("missing", ctypes.c_uint32),
    ]


# GDALProgressFunc: int (*)(double complete, const char *message, void *arg)
ProgressFunc = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double, ctypes.c_char_p, ctypes.c_void_p)


class _Opaque(ctypes.Structure):
    _fields_ = []


class _CEphemeris(_Opaque):
    pass


class _CCamera(_Opaque):
    pass


class _CTexture(_Opaque):
    pass


class _CTps(_Opaque):
    pass


# --- finding and declaring the library -----------------------------------

_HERE = os.path.dirname(os.path.abspath(__file__))


def _repo_target_dirs():
    """Cargo target directories of the repository holding this file."""
    dirs = []
    env = os.environ.get("CARGO_TARGET_DIR")
    if env:
        dirs.append(env)
    root = _HERE
    for _ in range(4):
        cfg = os.path.join(root, ".cargo", "config.toml")
        if os.path.isfile(cfg):
            try:
                with open(cfg, encoding="utf-8") as f:
                    m = re.search(r'^\s*target-dir\s*=\s*"([^"]+)"', f.read(), re.M)
                if m:
                    d = m.group(1)
                    dirs.append(d if os.path.isabs(d) else os.path.join(root, d))
            except OSError:
                pass
        if os.path.isfile(os.path.join(root, "Cargo.toml")):
            dirs.append(os.path.join(root, "target"))
        root = os.path.dirname(root)
    return dirs


def _candidates():
    env = os.environ.get("ISSGEO_LIB")
    if env:
        # An explicit choice is final: no silent fallback to another copy.
        return [env]
    c = [os.path.join(_HERE, "libissgeo.so")]
    c += [os.path.join(d, "release", "libissgeo.so") for d in _repo_target_dirs()]
    return c


def _load():
    tried = []
    for path in _candidates():
        if os.path.isfile(path):
            return ctypes.CDLL(path), path
        tried.append(path)
    if os.environ.get("ISSGEO_LIB"):
        raise OSError(f"ISSGEO_LIB={os.environ['ISSGEO_LIB']}: no such file")
    for name in ("libissgeo.so", ctypes.util.find_library("issgeo")):
        if not name:
            continue
        try:
            return ctypes.CDLL(name), name
        except OSError:
            tried.append(name)
    raise OSError("libissgeo.so not found; tried: " + ", ".join(tried) + " (set ISSGEO_LIB)")


_lib, library_path = _load()

_c_double_p = ctypes.POINTER(ctypes.c_double)
_c_int_p = ctypes.POINTER(ctypes.c_int)
_i32 = ctypes.c_int32
_size = ctypes.c_size_t

# Every function of include/issgeo.h: name -> (restype, argtypes).
_PROTOTYPES = {
    "issgeo_version": (ctypes.c_char_p, []),
    "issgeo_build_info": (ctypes.c_char_p, []),
    "issgeo_photo_intrinsics": (
        _i32,
        [ctypes.c_char_p, _c_double_p, ctypes.POINTER(Intrinsics), _c_double_p],
    ),
    "issgeo_camera_new": (
        _i32,
        [
            ctypes.POINTER(Intrinsics),
            ctypes.POINTER(IssState),
            ctypes.POINTER(Pointing),
            _i32,
            ctypes.POINTER(ctypes.POINTER(_CCamera)),
        ],
    ),
    "issgeo_camera_free": (None, [ctypes.POINTER(_CCamera)]),
    "issgeo_camera_latlon": (
        _i32,
        [ctypes.POINTER(_CCamera), _c_double_p, _c_double_p, _size, _size],
    ),
    "issgeo_camera_size": (
        _i32,
        [ctypes.POINTER(_CCamera), ctypes.POINTER(ctypes.c_uint32), ctypes.POINTER(ctypes.c_uint32)],
    ),
    "issgeo_camera_pixel_to_ground": (
        _i32,
        [ctypes.POINTER(_CCamera), ctypes.c_double, ctypes.c_double, _c_double_p, _c_double_p],
    ),
    "issgeo_camera_ground_to_pixel": (
        _i32,
        [ctypes.POINTER(_CCamera), ctypes.c_double, ctypes.c_double, _c_double_p, _c_double_p],
    ),
    "issgeo_ephemeris_load": (
        _i32,
        [ctypes.POINTER(ctypes.c_char_p), _size, ctypes.POINTER(ctypes.POINTER(_CEphemeris))],
    ),
    "issgeo_ephemeris_count": (_i32, [ctypes.POINTER(_CEphemeris), ctypes.POINTER(_size)]),
    "issgeo_ephemeris_state": (
        _i32,
        [ctypes.POINTER(_CEphemeris), ctypes.c_double, ctypes.c_double, _i32, ctypes.POINTER(IssState)],
    ),
    "issgeo_ephemeris_free": (None, [ctypes.POINTER(_CEphemeris)]),
    "issgeo_texture_load": (_i32, [ctypes.c_char_p, ctypes.POINTER(ctypes.POINTER(_CTexture))]),
    "issgeo_texture_free": (None, [ctypes.POINTER(_CTexture)]),
    "issgeo_render_gray8": (
        _i32,
        [
            ctypes.POINTER(_CCamera),
            ctypes.POINTER(_CTexture),
            ctypes.c_float,
            ctypes.POINTER(ctypes.c_uint8),
            _size,
            _size,
        ],
    ),
    "issgeo_last_error_message": (ctypes.c_char_p, []),
    "issgeo_status_string": (ctypes.c_char_p, [_i32]),
    "issgeo_set_thread_count": (_i32, [ctypes.c_uint32]),
    "issgeo_debug_force_panic": (_i32, []),
    "issgeo_tps_new": (
        _i32,
        [ctypes.POINTER(Gcp), _size, ctypes.c_double, ctypes.POINTER(ctypes.POINTER(_CTps))],
    ),
    "issgeo_tps_merged_count": (_i32, [ctypes.POINTER(_CTps), ctypes.POINTER(_size)]),
    "issgeo_tps_transform": (
        _i32,
        [ctypes.POINTER(_CTps), _i32, _size, _c_double_p, _c_double_p],
    ),
    "issgeo_tps_gdal_transform": (
        ctypes.c_int,
        [ctypes.c_void_p, ctypes.c_int, ctypes.c_int, _c_double_p, _c_double_p, _c_double_p, _c_int_p],
    ),
    "issgeo_tps_free": (None, [ctypes.POINTER(_CTps)]),
    "issgeo_match_gcps": (
        _i32,
        [
            ctypes.POINTER(_CCamera),
            ctypes.POINTER(_CTexture),
            ctypes.c_char_p,
            ctypes.c_char_p,
            ctypes.POINTER(Gcp),
            _size,
            ctypes.POINTER(_size),
        ],
    ),
    "issgeo_georef_write": (
        _i32,
        [ctypes.c_char_p, ctypes.POINTER(Gcp), _size, ctypes.c_double, ctypes.c_char_p],
    ),
    "issgeo_pipeline_run": (
        _i32,
        [ctypes.c_char_p, _i32, ProgressFunc, ctypes.c_void_p, ctypes.POINTER(RunSummary)],
    ),
}

for _name, (_res, _args) in _PROTOTYPES.items():
    _f = getattr(_lib, _name)
    _f.restype = _res
    _f.argtypes = _args
del _name, _res, _args, _f


def _check(status):
    """Raise IssgeoError for a non-zero status, with this thread's message
    (read right after the call, on the same OS thread)."""
    if status != 0:
        msg = _lib.issgeo_last_error_message() or b""
        raise IssgeoError(status, msg.decode("utf-8", "replace"))


def _path_bytes(path):
    """A path as the C API wants it: str paths are encoded as the OS does
    (UTF-8, undecodable bytes kept by surrogateescape), bytes pass as is, so
    a path that is not UTF-8 reaches the library and is refused there."""
    return os.fsencode(path)


def _unix_seconds(t):
    if isinstance(t, _dt.datetime):
        if t.tzinfo is None:
            raise ValueError("naive datetime: give a UTC-aware datetime or UNIX seconds")
        return t.timestamp()
    return float(t)


def _double_view(buf, count, name):
    """A ctypes double array sharing memory with a writable buffer of at
    least ``count`` doubles (array.array('d'), bytearray, memoryview...)."""
    if buf is None:
        return None
    mv = memoryview(buf).cast("B")
    if mv.readonly:
        raise ValueError(f"{name} is read-only")
    if mv.nbytes < count * 8:
        raise ValueError(f"{name} holds {mv.nbytes // 8} doubles, {count} needed")
    return (ctypes.c_double * count).from_buffer(mv)


# --- module functions ------------------------------------------------------


def version():
    """The library version ("0.1.0")."""
    return _lib.issgeo_version().decode("utf-8")


def build_info():
    """Version, target and profile of the loaded library."""
    return _lib.issgeo_build_info().decode("utf-8")


def status_string(status):
    """The C name of a status code ("ISSGEO_OK", ...; "unknown status")."""
    return _lib.issgeo_status_string(int(status)).decode("utf-8")


def set_thread_count(threads):
    """Use ``threads`` worker threads for parallel work (0 = one per core)."""
    _check(_lib.issgeo_set_thread_count(int(threads)))


def _debug_force_panic():
    """Test hook of the C API: an internal panic, returned as ERR_PANIC."""
    _check(_lib.issgeo_debug_force_panic())


def match_gcps(camera, texture, photo, models_dir=None, capacity=2048):
    """GCPs from matching ``photo`` to the synthetic view of ``camera`` over
    ``texture`` (the matcher's inliers, ray-cast): a list of :class:`Gcp`."""
    n = _size()
    md = None if models_dir is None else _path_bytes(models_dir)
    arr = (Gcp * capacity)()
    st = _lib.issgeo_match_gcps(camera._live(), texture._live(), _path_bytes(photo), md, arr, capacity, ctypes.byref(n))
    if st == Status.ERR_BUFFER_TOO_SMALL:
        capacity = n.value
        arr = (Gcp * capacity)()
        st = _lib.issgeo_match_gcps(camera._live(), texture._live(), _path_bytes(photo), md, arr, capacity, ctypes.byref(n))
    _check(st)
    return [arr[i] for i in range(n.value)]


def georef_write(photo, gcps, out_tif, lambda_=0.0):
    """Warp ``photo`` through a TPS on ``gcps`` ((pixel, line, lon, lat)
    tuples or :class:`Gcp`) into an EPSG:4326 RGBA GeoTIFF ``out_tif``."""
    items = list(gcps)
    arr = (Gcp * max(len(items), 1))()
    for i, g in enumerate(items):
        arr[i] = g if isinstance(g, Gcp) else Gcp(i, float(g[0]), float(g[1]), float(g[2]), float(g[3]), 0.0)
    _check(_lib.issgeo_georef_write(_path_bytes(photo), arr, len(items), float(lambda_), _path_bytes(out_tif)))


def run_pipeline(experiment, force=False, progress=None):
    """Run every stage of the experiment (its exp.toml or folder).

    ``progress(fraction, message) -> bool`` is called as the run goes; return
    False to cancel (raises IssgeoError with Status.ERR_CANCELLED; the files
    written so far are complete). Returns a :class:`RunSummary`; per-frame
    outcomes are in the experiment's status.json."""
    errors = []

    def _cb(fraction, message, _arg):
        if progress is None:
            return 1
        try:
            return 1 if progress(fraction, (message or b"").decode("utf-8", "replace")) else 0
        except BaseException as e:  # never let a Python exception unwind into C
            errors.append(e)
            return 0

    cb = ProgressFunc(_cb)
    s = RunSummary()
    status = _lib.issgeo_pipeline_run(_path_bytes(experiment), 1 if force else 0, cb, None, ctypes.byref(s))
    if errors:
        raise errors[0]
    _check(status)
    return s


def photo_intrinsics(photo, sensor_override_mm=None):
    """Read a photo's EXIF: returns (:class:`Intrinsics`, UNIX time in s).
    ``sensor_override_mm`` = (width, height) replaces the camera model's
    sensor."""
    k = Intrinsics()
    t = ctypes.c_double()
    sensor = None
    if sensor_override_mm is not None:
        w, h = sensor_override_mm
        sensor = (ctypes.c_double * 2)(float(w), float(h))
    _check(_lib.issgeo_photo_intrinsics(_path_bytes(photo), sensor, ctypes.byref(k), ctypes.byref(t)))
    return k, t.value


class _Handle:
    """An owned C handle, released once by ``close()``."""

    _free = None  # set by subclasses (kept on the class for interpreter shutdown)

    def __init__(self, ptr):
        self._ptr = ptr

    @property
    def closed(self):
        return self._ptr is None

    def _live(self):
        if self._ptr is None:
            raise ValueError(f"{type(self).__name__} is closed")
        return self._ptr

    def close(self):
        ptr, self._ptr = getattr(self, "_ptr", None), None
        if ptr is not None:
            type(self)._free(ptr)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


class Ephemeris(_Handle):
    """Loaded ISS element sets (TLE files, OMM JSON, folders)."""

    _free = _lib.issgeo_ephemeris_free

    @classmethod
    def load(cls, paths):
        """Load one path or a list of paths (str or bytes)."""
        if isinstance(paths, (str, bytes, os.PathLike)):
            paths = [paths]
        encoded = [_path_bytes(p) for p in paths]
        arr = (ctypes.c_char_p * max(len(encoded), 1))(*encoded)
        out = ctypes.POINTER(_CEphemeris)()
        _check(_lib.issgeo_ephemeris_load(arr, len(encoded), ctypes.byref(out)))
        return cls(out)

    @property
    def count(self):
        """Number of element sets loaded."""
        n = _size()
        _check(_lib.issgeo_ephemeris_count(self._live(), ctypes.byref(n)))
        return n.value

    def state(self, t, max_gap_days=3.0, earth=EARTH_WGS84):
        """The ISS state (:class:`IssState`) at ``t`` (UNIX seconds or an
        aware datetime), from the element set closest in epoch."""
        s = IssState()
        _check(
            _lib.issgeo_ephemeris_state(
                self._live(), _unix_seconds(t), float(max_gap_days), int(earth), ctypes.byref(s)
            )
        )
        return s


class Texture(_Handle):
    """An equirectangular night-lights texture (JPEG, PNG, EXR, GDAL raster)."""

    _free = _lib.issgeo_texture_free

    @classmethod
    def load(cls, path):
        out = ctypes.POINTER(_CTexture)()
        _check(_lib.issgeo_texture_load(_path_bytes(path), ctypes.byref(out)))
        return cls(out)


class Camera(_Handle):
    """A placed camera: intrinsics, ISS state, pointing and Earth model."""

    _free = _lib.issgeo_camera_free

    def __init__(self, intrinsics, state, pointing, earth=EARTH_WGS84):
        """``pointing`` is a :class:`Pointing` or (yaw, pitch, roll[, mode])
        in degrees (mode defaults to :data:`MODE_NORTH`)."""
        self._ptr = None
        if not isinstance(pointing, Pointing):
            p = tuple(pointing)
            mode = p[3] if len(p) > 3 else MODE_NORTH
            pointing = Pointing(float(p[0]), float(p[1]), float(p[2]), int(mode))
        out = ctypes.POINTER(_CCamera)()
        _check(
            _lib.issgeo_camera_new(
                ctypes.byref(intrinsics), ctypes.byref(state), ctypes.byref(pointing), int(earth), ctypes.byref(out)
            )
        )
        super().__init__(out)

    @classmethod
    def from_photo(cls, photo, ephemeris, pointing, earth=EARTH_WGS84, max_gap_days=3.0, sensor_override_mm=None):
        """The camera of a photo: EXIF intrinsics and time, ISS state from
        ``ephemeris`` at that time."""
        k, t = photo_intrinsics(photo, sensor_override_mm)
        return cls(k, ephemeris.state(t, max_gap_days, earth), pointing, earth)

    @property
    def size(self):
        """(width, height) in pixels."""
        w, h = ctypes.c_uint32(), ctypes.c_uint32()
        _check(_lib.issgeo_camera_size(self._live(), ctypes.byref(w), ctypes.byref(h)))
        return w.value, h.value

    def latlon_into(self, lat_deg, lon_deg, stride):
        """Latitude and longitude (degrees) of every pixel centre into
        caller buffers of doubles (rows of ``stride`` doubles; either may be
        None). Off-Earth pixels are NaN."""
        if lat_deg is None and lon_deg is None:
            need = 0
        else:
            need = min(memoryview(b).cast("B").nbytes // 8 for b in (lat_deg, lon_deg) if b is not None)
        lat = _double_view(lat_deg, need, "lat_deg")
        lon = _double_view(lon_deg, need, "lon_deg")
        _check(_lib.issgeo_camera_latlon(self._live(), lat, lon, int(stride), need))

    def latlon(self, stride=None):
        """(lat, lon, stride): two new array.array('d') of height rows of
        ``stride`` (default: width) doubles."""
        w, h = self.size
        stride = w if stride is None else int(stride)
        n = stride * (h - 1) + w if h > 0 else 0
        lat = array.array("d", bytes(8 * n))
        lon = array.array("d", bytes(8 * n))
        self.latlon_into(lat, lon, stride)
        return lat, lon, stride

    def pixel_to_ground(self, px, py):
        """(lat, lon) in degrees seen at pixel position (px, py)."""
        la, lo = ctypes.c_double(), ctypes.c_double()
        _check(_lib.issgeo_camera_pixel_to_ground(self._live(), float(px), float(py), ctypes.byref(la), ctypes.byref(lo)))
        return la.value, lo.value

    def ground_to_pixel(self, lat_deg, lon_deg):
        """(px, py) of a ground point (may lie outside the image)."""
        px, py = ctypes.c_double(), ctypes.c_double()
        _check(
            _lib.issgeo_camera_ground_to_pixel(
                self._live(), float(lat_deg), float(lon_deg), ctypes.byref(px), ctypes.byref(py)
            )
        )
        return px.value, py.value

    def render_gray8(self, texture, exposure=1.0, stride=None, out=None):
        """See :func:`render_gray8`."""
        return render_gray8(self, texture, exposure, stride, out)


def render_gray8(camera, texture, exposure=1.0, stride=None, out=None):
    """Render the camera's synthetic night view as 8-bit grey. Writes into
    ``out`` (a writable bytes-like buffer, rows of ``stride`` bytes) or into
    a new bytearray; returns (buffer, stride)."""
    w, h = camera.size
    stride = w if stride is None else int(stride)
    if out is None:
        out = bytearray(stride * (h - 1) + w if h > 0 else 0)
    mv = memoryview(out).cast("B")
    if mv.readonly:
        raise ValueError("out is read-only")
    n = mv.nbytes
    buf = (ctypes.c_uint8 * max(n, 1)).from_buffer(mv) if n else (ctypes.c_uint8 * 1)()
    _check(_lib.issgeo_render_gray8(camera._live(), texture._live(), float(exposure), buf, stride, n))
    return out, stride


class Tps(_Handle):
    """Thin-plate splines through GCPs: photo (pixel, line) <-> (lon, lat)."""

    _free = _lib.issgeo_tps_free

    def __init__(self, gcps, lambda_=0.0):
        """``gcps``: (pixel, line, lon, lat) tuples (a 5th item is z, metres),
        or :class:`Gcp`. ``lambda_`` >= 0 regularises (0 interpolates)."""
        self._ptr = None
        items = list(gcps)
        arr = (Gcp * max(len(items), 1))()
        for i, g in enumerate(items):
            if isinstance(g, Gcp):
                arr[i] = g
            else:
                z = g[4] if len(g) > 4 else 0.0
                arr[i] = Gcp(i, float(g[0]), float(g[1]), float(g[2]), float(g[3]), float(z))
        out = ctypes.POINTER(_CTps)()
        _check(_lib.issgeo_tps_new(arr, len(items), float(lambda_), ctypes.byref(out)))
        super().__init__(out)

    @property
    def merged_count(self):
        """How many input GCPs were merged into others (duplicates)."""
        n = _size()
        _check(_lib.issgeo_tps_merged_count(self._live(), ctypes.byref(n)))
        return n.value

    def transform(self, points, dst_to_src=False):
        """Transform (x, y) points: (pixel, line) -> (lon, lat), or back when
        ``dst_to_src``. Returns a list of (x, y)."""
        pts = list(points)
        n = len(pts)
        xs = (ctypes.c_double * max(n, 1))(*[float(p[0]) for p in pts])
        ys = (ctypes.c_double * max(n, 1))(*[float(p[1]) for p in pts])
        _check(_lib.issgeo_tps_transform(self._live(), 1 if dst_to_src else 0, n, xs, ys))
        return [(xs[i], ys[i]) for i in range(n)]

    def pixel_to_lonlat(self, points):
        return self.transform(points, False)

    def lonlat_to_pixel(self, points):
        return self.transform(points, True)

    def gdal_transform(self, points, dst_to_src=False):
        """Through ``issgeo_tps_gdal_transform`` (GDALTransformerFunc): returns
        (list of (x, y), list of per-point success flags)."""
        pts = list(points)
        n = len(pts)
        xs = (ctypes.c_double * max(n, 1))(*[float(p[0]) for p in pts])
        ys = (ctypes.c_double * max(n, 1))(*[float(p[1]) for p in pts])
        ok = (ctypes.c_int * max(n, 1))()
        handle = ctypes.cast(self._live(), ctypes.c_void_p)
        if not _lib.issgeo_tps_gdal_transform(handle, 1 if dst_to_src else 0, n, xs, ys, None, ok):
            raise IssgeoError(Status.ERR_INVALID_ARGUMENT, "issgeo_tps_gdal_transform returned FALSE")
        return [(xs[i], ys[i]) for i in range(n)], [bool(ok[i]) for i in range(n)]

    @property
    def gdal_transformer(self):
        """(function address, argument address) to hand to GDAL as a
        GDALTransformerFunc and its pTransformerArg; valid while this object
        is open."""
        func = ctypes.cast(_lib.issgeo_tps_gdal_transform, ctypes.c_void_p).value
        return func, ctypes.cast(self._live(), ctypes.c_void_p).value
