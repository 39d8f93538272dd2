"""Tests of the ctypes module issgeo.py against a built libissgeo.so.

Run: python3 examples/python/test_issgeo.py  (standard library only)
Environment: ISSGEO_LIB (the library; otherwise issgeo.py searches),
ISSGEO_TEST_TLE, ISSGEO_TEST_PHOTO, ISSGEO_TEST_TEXTURE (default: data/ of
the repository; a small texture keeps the render fast), ISSGEO_TEST_VERSION
(the version the library must report).
"""

import array
import datetime as dt
import math
import os
import sys
import threading
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import issgeo  # noqa: E402
from issgeo import IssgeoError, Status  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(HERE))
TLE = os.environ.get("ISSGEO_TEST_TLE", os.path.join(ROOT, "data", "tle"))
PHOTO = os.environ.get("ISSGEO_TEST_PHOTO", os.path.join(ROOT, "data", "photos", "ISS053-E-13244.JPG"))
TEXTURE = os.environ.get(
    "ISSGEO_TEST_TEXTURE", os.path.join(ROOT, "data", "textures", "BlackMarble_VIIRS_4096x2048.jpg")
)
# EXIF time of ISS053-E-13244: 2017-09-10T01:14:26Z.
PHOTO_UNIX_S = 1505006066.0
POINTING = (0.0, 46.0, 8.0, issgeo.MODE_NORTH)


class Errors(unittest.TestCase):
    def assertStatus(self, status, fn, *args, **kw):
        with self.assertRaises(IssgeoError) as cm:
            fn(*args, **kw)
        self.assertEqual(cm.exception.status, status, cm.exception)
        self.assertTrue(cm.exception.message, "a failure carries a message")
        return cm.exception


class Library(Errors):
    def test_library_and_version(self):
        if os.environ.get("ISSGEO_LIB"):
            self.assertEqual(issgeo.library_path, os.environ["ISSGEO_LIB"])
        want = os.environ.get("ISSGEO_TEST_VERSION")
        self.assertTrue(issgeo.version())
        if want:
            self.assertEqual(issgeo.version(), want)

    def test_status_codes_match_the_c_names(self):
        for s in Status:
            self.assertEqual(issgeo.status_string(s), "ISSGEO_" + s.name)
        self.assertEqual(issgeo.status_string(-7), "unknown status")
        self.assertEqual(issgeo.status_string(len(Status)), "unknown status")

    def test_panic_becomes_a_status_and_the_library_stays_usable(self):
        e = self.assertStatus(Status.ERR_PANIC, issgeo._debug_force_panic)
        self.assertIn("internal error", e.message)
        with issgeo.Ephemeris.load(TLE) as eph:
            self.assertGreater(eph.count, 0)

    def test_thread_count(self):
        self.assertStatus(Status.ERR_INVALID_ARGUMENT, issgeo.set_thread_count, 5000)
        issgeo.set_thread_count(0)

    def test_error_message_is_per_thread(self):
        seen = {}

        def worker():
            try:
                issgeo.Ephemeris.load("/nonexistent/thread/a.tle")
            except IssgeoError as e:
                seen["thread"] = e.message

        t = threading.Thread(target=worker)
        t.start()
        t.join()
        with self.assertRaises(IssgeoError) as cm:
            issgeo.Ephemeris.load("/nonexistent/main/b.tle")
        self.assertIn("/nonexistent/thread/a.tle", seen["thread"])
        self.assertIn("/nonexistent/main/b.tle", cm.exception.message)
        self.assertNotIn("/thread/", cm.exception.message)


class Orbit(Errors):
    def test_bad_paths(self):
        e = self.assertStatus(Status.ERR_IO, issgeo.Ephemeris.load, "/nonexistent/issgeo/tle")
        self.assertIn("/nonexistent/issgeo/tle", e.message)
        self.assertIn("/nonexistent/issgeo/tle", str(e))
        # Bytes that are not UTF-8 reach the library, as bytes or as a str
        # holding them (surrogateescape, what os.listdir gives).
        self.assertStatus(Status.ERR_UTF8, issgeo.Ephemeris.load, b"/tmp/\xff\xfe.tle")
        self.assertStatus(Status.ERR_UTF8, issgeo.Ephemeris.load, "/tmp/\udcff\udcfe.tle")
        self.assertStatus(Status.ERR_INVALID_ARGUMENT, issgeo.Ephemeris.load, [])
        self.assertStatus(Status.ERR_IO, issgeo.Ephemeris.load, [TLE, "/nonexistent/second"])

    def test_state_at_the_photo_time(self):
        with issgeo.Ephemeris.load([TLE]) as eph:
            self.assertGreater(eph.count, 0)
            s = eph.state(PHOTO_UNIX_S)
            self.assertAlmostEqual(s.subpoint_lat_deg, 38.77, delta=0.01)
            self.assertAlmostEqual(s.subpoint_lon_deg, 6.59, delta=0.01)
            self.assertTrue(400e3 < s.altitude_m < 420e3, s.altitude_m)
            self.assertLessEqual(abs(s.epoch_gap_s), 3 * 86400)
            r = math.sqrt(sum(c * c for c in s.pos_ecef_m))
            self.assertTrue(6.7e6 < r < 6.8e6, r)
            aware = dt.datetime.fromtimestamp(PHOTO_UNIX_S, dt.timezone.utc)
            s2 = eph.state(aware)
            self.assertEqual(tuple(s2.pos_ecef_m), tuple(s.pos_ecef_m))
            with self.assertRaises(ValueError):
                eph.state(aware.replace(tzinfo=None))
            self.assertStatus(Status.ERR_INVALID_ARGUMENT, eph.state, float("nan"))
            self.assertStatus(Status.ERR_NO_DATA, eph.state, PHOTO_UNIX_S + 3.0e8)
            self.assertStatus(Status.ERR_INVALID_ARGUMENT, eph.state, PHOTO_UNIX_S, 3.0, 7)
            sphere = eph.state(PHOTO_UNIX_S, earth=issgeo.EARTH_SPHERE)
            # Geodetic and spherical latitude differ by up to 0.19° at 45°.
            self.assertGreater(abs(sphere.subpoint_lat_deg - s.subpoint_lat_deg), 0.05)
        self.assertTrue(eph.closed)
        with self.assertRaises(ValueError):
            eph.count
        eph.close()  # twice is fine


class CameraTests(Errors):
    @classmethod
    def setUpClass(cls):
        cls.eph = issgeo.Ephemeris.load(TLE)
        cls.k, cls.t = issgeo.photo_intrinsics(PHOTO)
        cls.state = cls.eph.state(cls.t)

    @classmethod
    def tearDownClass(cls):
        cls.eph.close()

    def test_photo_intrinsics(self):
        self.assertEqual((self.k.width_px, self.k.height_px), (640, 426))
        self.assertAlmostEqual(self.k.focal_mm, 24.0, delta=1e-9)
        self.assertAlmostEqual(self.t, PHOTO_UNIX_S, delta=1e-3)
        k2, _ = issgeo.photo_intrinsics(PHOTO, sensor_override_mm=(30.0, 20.0))
        self.assertEqual((k2.sensor_width_mm, k2.sensor_height_mm), (30.0, 20.0))
        self.assertStatus(Status.ERR_IO, issgeo.photo_intrinsics, "/nonexistent.jpg")
        self.assertStatus(Status.ERR_UTF8, issgeo.photo_intrinsics, b"/tmp/\xc3(.jpg")
        with self.assertRaises(IssgeoError):
            issgeo.photo_intrinsics(TLE)  # a folder is not a photo

    def test_bad_camera(self):
        self.assertStatus(Status.ERR_INVALID_ARGUMENT, issgeo.Camera, self.k, self.state, (0.0, 46.0, 8.0, 9))
        bad = issgeo.Intrinsics.from_buffer_copy(self.k)
        bad.focal_mm = -1.0
        self.assertStatus(Status.ERR_INVALID_ARGUMENT, issgeo.Camera, bad, self.state, POINTING)
        self.assertStatus(Status.ERR_INVALID_ARGUMENT, issgeo.Camera, self.k, self.state, POINTING, 7)

    def test_latlon_pixel_ground(self):
        with issgeo.Camera.from_photo(PHOTO, self.eph, POINTING) as cam:
            w, h = cam.size
            self.assertEqual((w, h), (640, 426))
            lat, lon, stride = cam.latlon(stride=w + 3)
            self.assertEqual(len(lat), stride * (h - 1) + w)
            bottom = (h - 1) * stride + w // 2
            self.assertTrue(38.8 < lat[bottom] < 42.0, lat[bottom])
            self.assertTrue(math.isnan(lat[5]) or lat[5] > lat[bottom])
            # The ray of one pixel centre is the one latlon cast for it.
            r, c = 300, 320
            la, lo = cam.pixel_to_ground(c + 0.5, r + 0.5)
            self.assertAlmostEqual(la, lat[r * stride + c], delta=1e-7)
            self.assertAlmostEqual(lo, lon[r * stride + c], delta=1e-7)
            px, py = cam.ground_to_pixel(la, lo)
            self.assertAlmostEqual(px, c + 0.5, delta=0.01)
            self.assertAlmostEqual(py, r + 0.5, delta=0.01)
            # Only one of the two buffers, into caller memory.
            only_lat = array.array("d", bytes(8 * (w * h)))
            cam.latlon_into(only_lat, None, w)
            self.assertEqual(only_lat[r * w + c], lat[r * stride + c])
            short = array.array("d", bytes(8 * (w * h - 1)))
            self.assertStatus(Status.ERR_BUFFER_TOO_SMALL, cam.latlon_into, short, None, w)
            self.assertStatus(Status.ERR_INVALID_ARGUMENT, cam.latlon_into, only_lat, None, w - 1)
            self.assertStatus(Status.ERR_NULL_POINTER, cam.latlon_into, None, None, w)
            with self.assertRaises(ValueError):
                cam.latlon_into(bytes(8 * w * h), None, w)  # read-only
            self.assertStatus(Status.ERR_NO_DATA, cam.pixel_to_ground, 320.5, -5000.0)
            self.assertStatus(Status.ERR_NO_DATA, cam.ground_to_pixel, -38.0, -173.0)
            self.assertStatus(Status.ERR_INVALID_ARGUMENT, cam.ground_to_pixel, 123.0, 0.0)
        with self.assertRaises(ValueError):
            cam.size

    def test_render(self):
        with issgeo.Texture.load(TEXTURE) as tex, issgeo.Camera(self.k, self.state, POINTING) as cam:
            w, h = cam.size
            stride = w + 16
            out = bytearray(b"\xab" * (stride * (h - 1) + w))
            cam.render_gray8(tex, 1.0, stride, out)
            lit = sum(1 for r in range(h) for v in out[r * stride : r * stride + w] if v > 40)
            self.assertGreater(lit, 1000)
            pads = [out[r * stride + w + i] for r in range(h - 1) for i in range(16)]
            self.assertEqual(set(pads), {0xAB}, "padding bytes of the stride are left alone")
            issgeo.set_thread_count(1)
            try:
                one, _ = issgeo.render_gray8(cam, tex, 1.0, stride, bytearray(b"\xab" * len(out)))
            finally:
                issgeo.set_thread_count(0)
            self.assertEqual(one, out, "same bytes with one thread")
            tight, s = cam.render_gray8(tex)
            self.assertEqual((s, len(tight)), (w, w * h))
            self.assertStatus(Status.ERR_INVALID_ARGUMENT, cam.render_gray8, tex, 0.0)
            self.assertStatus(Status.ERR_BUFFER_TOO_SMALL, cam.render_gray8, tex, 1.0, w, bytearray(w * h - 1))
        with self.assertRaises(IssgeoError) as cm:
            issgeo.Texture.load("/nonexistent/night.png")
        self.assertIn("/nonexistent/night.png", cm.exception.message)


def grid_gcps():
    """25 GCPs of a smooth non-affine map (as tests/c/api_smoke.c)."""
    g = []
    for i in range(5):
        for j in range(5):
            p, l = 100.0 * i + 0.5, 80.0 * j + 0.5
            g.append((p, l, 2.0 + 0.001 * p + 1e-7 * p * l, 45.0 - 0.0012 * l))
    return g


class TpsTests(Errors):
    def test_fit_and_transform_both_ways(self):
        g = grid_gcps()
        with issgeo.Tps(g + [g[7]]) as tps:
            self.assertEqual(tps.merged_count, 1)
            (x0, y0), (x1, y1) = tps.pixel_to_lonlat([g[12][:2], (250.0, 170.0)])
            self.assertAlmostEqual(x0, g[12][2], delta=1e-9)
            self.assertAlmostEqual(y0, g[12][3], delta=1e-9)
            back = tps.lonlat_to_pixel([(x0, y0), (x1, y1)])
            self.assertAlmostEqual(back[0][0], g[12][0], delta=1e-6)
            self.assertAlmostEqual(back[1][0], 250.0, delta=0.05)
            self.assertAlmostEqual(back[1][1], 170.0, delta=0.05)
            self.assertEqual(tps.transform([]), [])
            self.assertStatus(Status.ERR_INVALID_ARGUMENT, tps.transform, [(float("nan"), 1.0)])
            pts, ok = tps.gdal_transform([g[0][:2], (float("nan"), 0.0), g[24][:2]])
            self.assertEqual(ok, [True, False, True])
            self.assertAlmostEqual(pts[2][0], g[24][2], delta=1e-9)
            self.assertAlmostEqual(pts[2][1], g[24][3], delta=1e-9)
            func, arg = tps.gdal_transformer
            self.assertTrue(func and arg)

    def test_bad_fits(self):
        g = grid_gcps()
        with self.assertRaises(IssgeoError) as cm:
            issgeo.Tps(g[:2])
        self.assertNotEqual(cm.exception.status, Status.OK)
        self.assertStatus(Status.ERR_INVALID_ARGUMENT, issgeo.Tps, g, -1.0)
        nan = list(g)
        nan[3] = (nan[3][0], nan[3][1], float("nan"), nan[3][3])
        self.assertStatus(Status.ERR_INVALID_ARGUMENT, issgeo.Tps, nan)
        collinear = [(float(i), float(i), float(i), float(i)) for i in range(10)]
        with self.assertRaises(IssgeoError):
            issgeo.Tps(collinear)


class GeorefTests(Errors):
    def test_georef_write_refuses_too_few_gcps(self):
        e = self.assertStatus(
            Status.ERR_INVALID_ARGUMENT,
            issgeo.georef_write,
            PHOTO,
            [(10.0, 20.0, 5.0, 40.0), (110.0, 70.0, 6.0, 40.5), (210.0, 20.0, 7.0, 41.0)],
            "/tmp/issgeo_py_never.tif",
        )
        self.assertIn("too_few_gcps", e.message)
        self.assertFalse(os.path.exists("/tmp/issgeo_py_never.tif"))


class PipelineTests(Errors):
    def test_missing_experiment_and_cancellation(self):
        import shutil
        import tempfile

        self.assertStatus(Status.ERR_IO, issgeo.run_pipeline, "/nonexistent/issgeo/exp")
        with tempfile.TemporaryDirectory() as d:
            os.mkdir(os.path.join(d, "raw"))
            shutil.copy(PHOTO, os.path.join(d, "raw", os.path.basename(PHOTO)))
            with open(os.path.join(d, "exp.toml"), "w") as f:
                f.write('[experiment]\nmission = "ISS053"\n[orbit]\ntle = ["%s"]\n' % TLE)
            calls = []

            def stop(fraction, message):
                calls.append((fraction, message))
                return False

            e = self.assertStatus(Status.ERR_CANCELLED, issgeo.run_pipeline, d, progress=stop)
            self.assertIn("cancelled", e.message)
            self.assertEqual(calls, [(0.0, "orient")])
            with open(os.path.join(d, "exp.toml"), "w") as f:
                f.write("[search]\npich = 3\n")
            e = self.assertStatus(Status.ERR_DECODE, issgeo.run_pipeline, d)
            self.assertIn("pich", e.message)

            def boom(fraction, message):
                raise RuntimeError("from the callback")

            with open(os.path.join(d, "exp.toml"), "w") as f:
                f.write('[experiment]\nmission = "ISS053"\n[orbit]\ntle = ["%s"]\n' % TLE)
            with self.assertRaises(RuntimeError):
                issgeo.run_pipeline(d, progress=boom)


if __name__ == "__main__":
    result = unittest.main(exit=False, verbosity=2).result
    if result.wasSuccessful():
        print("all Python API checks passed")
    sys.exit(0 if result.wasSuccessful() else 1)
