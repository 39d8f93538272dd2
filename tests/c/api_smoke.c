/* Exercises the whole C API of libissgeo, error paths included.
 * usage: api_smoke TLE_DIR PHOTO TEXTURE
 * Exit status 0 when every check passes; prints the first failing check. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "issgeo.h"
#include "issgeo.h" /* included twice on purpose: the include guard must hold */

static int failures = 0;
#define CHECK(cond, ...)                                   \
    do {                                                   \
        if (!(cond)) {                                     \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__); \
            fprintf(stderr, __VA_ARGS__);                  \
            fprintf(stderr, " [last error: %s]\n", issgeo_last_error_message()); \
            failures++;                                    \
        }                                                  \
    } while (0)

static int stop_at_once(double complete, const char *message, void *arg) {
    (void)complete;
    (void)message;
    (void)arg;
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 5) {
        fprintf(stderr, "usage: %s TLE_DIR PHOTO TEXTURE EXPERIMENT_DIR\n", argv[0]);
        return 2;
    }
    const char *tle_dir = argv[1], *photo = argv[2], *texture_path = argv[3], *exp_dir = argv[4];

    CHECK(strlen(issgeo_version()) > 0, "version");
    CHECK(strstr(issgeo_build_info(), issgeo_version()) != NULL, "build info has the version: %s", issgeo_build_info());
    /* The status codes are part of the ABI: their values never change. */
    CHECK(ISSGEO_OK == 0 && ISSGEO_ERR_NULL_POINTER == 1 && ISSGEO_ERR_INVALID_ARGUMENT == 2 &&
              ISSGEO_ERR_UTF8 == 3 && ISSGEO_ERR_BUFFER_TOO_SMALL == 4 && ISSGEO_ERR_IO == 5 &&
              ISSGEO_ERR_DECODE == 6 && ISSGEO_ERR_NO_DATA == 7 && ISSGEO_ERR_LIMITS == 8 &&
              ISSGEO_ERR_GDAL == 9 && ISSGEO_ERR_MODEL == 10 && ISSGEO_ERR_CANCELLED == 11 &&
              ISSGEO_ERR_PANIC == 12,
          "status codes pinned");
    CHECK(strcmp(issgeo_status_string(ISSGEO_OK), "ISSGEO_OK") == 0, "status string");
    CHECK(strcmp(issgeo_status_string(ISSGEO_ERR_PANIC), "ISSGEO_ERR_PANIC") == 0, "status string");
    CHECK(strcmp(issgeo_status_string(-7), "unknown status") == 0, "unknown status");

    /* Ephemeris: NULL pointers, bad paths, bad UTF-8, then the real thing. */
    IssgeoEphemeris *eph = (IssgeoEphemeris *)0x1; /* must stay untouched on failure */
    CHECK(issgeo_ephemeris_load(NULL, 1, &eph) == ISSGEO_ERR_NULL_POINTER, "NULL paths");
    CHECK(eph == (IssgeoEphemeris *)0x1, "out untouched");
    const char *missing[] = {"/nonexistent/issgeo/tle"};
    CHECK(issgeo_ephemeris_load(missing, 1, &eph) == ISSGEO_ERR_IO, "missing path");
    CHECK(strstr(issgeo_last_error_message(), "/nonexistent/issgeo/tle") != NULL, "message names the path");
    CHECK(eph == (IssgeoEphemeris *)0x1, "out untouched");
    const char *bad_utf8[] = {"/tmp/\xff\xfe.tle"};
    CHECK(issgeo_ephemeris_load(bad_utf8, 1, &eph) == ISSGEO_ERR_UTF8, "bad UTF-8");
    const char *null_entry[] = {NULL};
    CHECK(issgeo_ephemeris_load(null_entry, 1, &eph) == ISSGEO_ERR_NULL_POINTER, "NULL entry");
    CHECK(issgeo_ephemeris_load(missing, 0, &eph) == ISSGEO_ERR_INVALID_ARGUMENT, "zero count");
    const char *paths[] = {tle_dir};
    CHECK(issgeo_ephemeris_load(paths, 1, &eph) == ISSGEO_OK, "load TLEs");
    size_t count = 0;
    CHECK(issgeo_ephemeris_count(eph, &count) == ISSGEO_OK && count > 0, "count %zu", count);
    CHECK(issgeo_ephemeris_count(NULL, &count) == ISSGEO_ERR_NULL_POINTER, "NULL eph");

    /* Photo intrinsics. */
    IssgeoIntrinsics k;
    double t = 0;
    CHECK(issgeo_photo_intrinsics(NULL, NULL, &k, &t) == ISSGEO_ERR_NULL_POINTER, "NULL photo");
    CHECK(issgeo_photo_intrinsics("/nonexistent.jpg", NULL, &k, &t) == ISSGEO_ERR_IO, "missing photo");
    CHECK(issgeo_photo_intrinsics(tle_dir, NULL, &k, &t) != ISSGEO_OK, "a folder is not a photo");
    CHECK(issgeo_photo_intrinsics(photo, NULL, &k, &t) == ISSGEO_OK, "photo intrinsics");
    CHECK(k.width_px == 640 && k.height_px == 426, "size %ux%u", k.width_px, k.height_px);
    CHECK(fabs(k.focal_mm - 24.0) < 1e-9, "focal %f", k.focal_mm);
    CHECK(fabs(t - 1505006066.0) < 1e-3, "time %f", t); /* 2017-09-10T01:14:26Z */

    /* State at the photo time; a time years away is refused. */
    IssgeoIssState s;
    memset(&s, 0, sizeof s);
    CHECK(issgeo_ephemeris_state(eph, t + 3.0e8, 3.0, ISSGEO_EARTH_WGS84, &s) == ISSGEO_ERR_NO_DATA, "far time");
    CHECK(s.altitude_m == 0.0, "out untouched");
    CHECK(issgeo_ephemeris_state(eph, t, 3.0, 7, &s) == ISSGEO_ERR_INVALID_ARGUMENT, "bad earth model");
    CHECK(issgeo_ephemeris_state(eph, NAN, 3.0, ISSGEO_EARTH_WGS84, &s) == ISSGEO_ERR_INVALID_ARGUMENT, "NaN time");
    CHECK(issgeo_ephemeris_state(eph, t, 3.0, ISSGEO_EARTH_WGS84, &s) == ISSGEO_OK, "state");
    CHECK(fabs(s.subpoint_lat_deg - 38.77) < 0.01 && fabs(s.subpoint_lon_deg - 6.59) < 0.01,
          "sub-point %f %f", s.subpoint_lat_deg, s.subpoint_lon_deg);
    CHECK(s.altitude_m > 400e3 && s.altitude_m < 420e3, "altitude %f", s.altitude_m);

    /* Camera. */
    IssgeoPointing p = {0.0, 46.0, 8.0, ISSGEO_MODE_NORTH};
    IssgeoCamera *cam = NULL;
    IssgeoPointing bad_mode = p;
    bad_mode.mode = 9;
    CHECK(issgeo_camera_new(&k, &s, &bad_mode, ISSGEO_EARTH_WGS84, &cam) == ISSGEO_ERR_INVALID_ARGUMENT, "bad mode");
    IssgeoIntrinsics bad_k = k;
    bad_k.focal_mm = -1;
    CHECK(issgeo_camera_new(&bad_k, &s, &p, ISSGEO_EARTH_WGS84, &cam) == ISSGEO_ERR_INVALID_ARGUMENT, "bad focal");
    CHECK(cam == NULL, "out untouched");
    CHECK(issgeo_camera_new(&k, &s, &p, ISSGEO_EARTH_WGS84, &cam) == ISSGEO_OK, "camera");
    uint32_t w = 0, h = 0;
    CHECK(issgeo_camera_size(cam, &w, &h) == ISSGEO_OK && w == 640 && h == 426, "camera size");

    /* Per-pixel lat/lon into strided buffers; a short buffer is refused. */
    size_t stride = w + 3, len = stride * (h - 1) + w;
    double *lat = malloc(len * sizeof *lat), *lon = malloc(len * sizeof *lon);
    CHECK(issgeo_camera_latlon(cam, lat, lon, stride, len - 1) == ISSGEO_ERR_BUFFER_TOO_SMALL, "short buffer");
    CHECK(issgeo_camera_latlon(cam, lat, lon, w - 1, len) == ISSGEO_ERR_INVALID_ARGUMENT, "short stride");
    CHECK(issgeo_camera_latlon(cam, NULL, NULL, stride, len) == ISSGEO_ERR_NULL_POINTER, "both NULL");
    CHECK(issgeo_camera_latlon(cam, lat, lon, stride, len) == ISSGEO_OK, "latlon");
    size_t bottom = (size_t)(h - 1) * stride + w / 2;
    CHECK(lat[bottom] > 38.8 && lat[bottom] < 42.0, "bottom centre lat %f", lat[bottom]);
    CHECK(isnan(lat[5]) || lat[5] > lat[bottom], "top row is farther or off-Earth");

    /* Pixel <-> ground round trip. */
    double la = 0, lo = 0, px = 0, py = 0;
    CHECK(issgeo_camera_pixel_to_ground(cam, 320.5, 300.25, &la, &lo) == ISSGEO_OK, "pixel to ground");
    CHECK(issgeo_camera_ground_to_pixel(cam, la, lo, &px, &py) == ISSGEO_OK, "ground to pixel");
    CHECK(fabs(px - 320.5) < 0.01 && fabs(py - 300.25) < 0.01, "round trip %f %f", px, py);
    CHECK(issgeo_camera_pixel_to_ground(cam, 320.5, -5000.0, &la, &lo) == ISSGEO_ERR_NO_DATA, "ray into space");
    CHECK(issgeo_camera_ground_to_pixel(cam, -38.0, -173.0, &px, &py) == ISSGEO_ERR_NO_DATA, "antipode hidden");
    CHECK(issgeo_camera_ground_to_pixel(cam, 123.0, 0.0, &px, &py) == ISSGEO_ERR_INVALID_ARGUMENT, "lat > 90");

    /* Texture and render; the same bytes with one thread. */
    IssgeoTexture *tex = NULL;
    CHECK(issgeo_texture_load("/nonexistent.png", &tex) != ISSGEO_OK && tex == NULL, "missing texture");
    CHECK(issgeo_texture_load(texture_path, &tex) == ISSGEO_OK, "texture");
    size_t rstride = w + 16, rlen = rstride * (h - 1) + w;
    unsigned char *img = calloc(rlen, 1), *img1 = calloc(rlen, 1);
    CHECK(issgeo_render_gray8(cam, tex, 1.0f, img, rstride, rlen - 1) == ISSGEO_ERR_BUFFER_TOO_SMALL, "short image");
    CHECK(issgeo_render_gray8(cam, tex, 0.0f, img, rstride, rlen) == ISSGEO_ERR_INVALID_ARGUMENT, "zero exposure");
    CHECK(issgeo_render_gray8(cam, tex, 1.0f, img, rstride, rlen) == ISSGEO_OK, "render");
    size_t lit = 0;
    for (uint32_t r = 0; r < h; r++)
        for (uint32_t c = 0; c < w; c++)
            lit += img[r * rstride + c] > 40;
    CHECK(lit > 1000, "lit pixels %zu", lit);
    CHECK(issgeo_set_thread_count(1) == ISSGEO_OK, "one thread");
    CHECK(issgeo_render_gray8(cam, tex, 1.0f, img1, rstride, rlen) == ISSGEO_OK, "render, one thread");
    CHECK(memcmp(img, img1, rlen) == 0, "same bytes at 1 thread");
    CHECK(issgeo_set_thread_count(5000) == ISSGEO_ERR_INVALID_ARGUMENT, "absurd thread count");

    /* Thin-plate splines through GCPs, and GDAL's transformer signature. */
    {
        IssgeoGcp g[25];
        size_t n = 0;
        for (int i = 0; i < 5; i++)
            for (int j = 0; j < 5; j++) {
                double p = 100.0 * i + 0.5, l = 80.0 * j + 0.5;
                g[n].id = (int64_t)n;
                g[n].pixel = p;
                g[n].line = l;
                g[n].x = 2.0 + 0.001 * p + 1e-7 * p * l; /* a smooth, non-affine map */
                g[n].y = 45.0 - 0.0012 * l;
                g[n].z = 0.0;
                n++;
            }
        IssgeoTps *tps = (IssgeoTps *)0x1;
        CHECK(issgeo_tps_new(NULL, n, 0.0, &tps) == ISSGEO_ERR_NULL_POINTER, "tps NULL gcps");
        CHECK(issgeo_tps_new(g, 2, 0.0, &tps) != ISSGEO_OK && tps == (IssgeoTps *)0x1,
              "tps with 2 points fails, out untouched");
        CHECK(issgeo_tps_new(g, n, -1.0, &tps) == ISSGEO_ERR_INVALID_ARGUMENT, "negative lambda");
        IssgeoGcp bad = g[3];
        bad.x = NAN;
        IssgeoGcp withnan[25];
        memcpy(withnan, g, sizeof g);
        withnan[3] = bad;
        CHECK(issgeo_tps_new(withnan, n, 0.0, &tps) == ISSGEO_ERR_INVALID_ARGUMENT, "NaN GCP");
        IssgeoGcp dup[26];
        memcpy(dup, g, sizeof g);
        dup[25] = g[7];
        CHECK(issgeo_tps_new(dup, 26, 0.0, &tps) == ISSGEO_OK, "duplicate GCP merged");
        size_t merged = 0;
        CHECK(issgeo_tps_merged_count(tps, &merged) == ISSGEO_OK && merged == 1, "merged %zu", merged);
        double x[2] = {g[12].pixel, 250.0}, y[2] = {g[12].line, 170.0};
        CHECK(issgeo_tps_transform(tps, 0, 2, x, y) == ISSGEO_OK, "forward");
        CHECK(fabs(x[0] - g[12].x) < 1e-9 && fabs(y[0] - g[12].y) < 1e-9, "interpolates %g %g", x[0], y[0]);
        CHECK(issgeo_tps_transform(tps, 1, 2, x, y) == ISSGEO_OK, "inverse");
        CHECK(fabs(x[0] - g[12].pixel) < 1e-6 && fabs(x[1] - 250.0) < 0.05 && fabs(y[1] - 170.0) < 0.05,
              "round trip %g %g", x[1], y[1]);
        double nx = NAN, ny = 1.0;
        CHECK(issgeo_tps_transform(tps, 0, 1, &nx, &ny) == ISSGEO_ERR_INVALID_ARGUMENT && ny == 1.0,
              "NaN point refused, nothing written");
        CHECK(issgeo_tps_transform(NULL, 0, 1, &nx, &ny) == ISSGEO_ERR_NULL_POINTER, "NULL tps");
        double gx[3] = {g[0].pixel, NAN, g[24].pixel}, gy[3] = {g[0].line, 0.0, g[24].line}, gz[3] = {0};
        int ok[3] = {9, 9, 9};
        CHECK(issgeo_tps_gdal_transform(tps, 0, 3, gx, gy, gz, ok) == 1, "GDAL transformer");
        CHECK(ok[0] == 1 && ok[1] == 0 && ok[2] == 1, "per-point success %d %d %d", ok[0], ok[1], ok[2]);
        CHECK(fabs(gx[2] - g[24].x) < 1e-9 && fabs(gy[2] - g[24].y) < 1e-9, "GDAL transformer value");
        CHECK(issgeo_tps_gdal_transform(NULL, 0, 3, gx, gy, gz, ok) == 0, "NULL arg is FALSE");
        CHECK(issgeo_tps_gdal_transform(tps, 1, 3, gx, gy, NULL, ok) == 1, "z may be NULL");
        issgeo_tps_free(tps);
        issgeo_tps_free(NULL);
    }

    /* Matching and georeferencing: the error paths (the matcher itself runs
     * in tests/examples.rs, too slow for valgrind). */
    {
        IssgeoGcp g[8];
        size_t n = 777;
        CHECK(issgeo_match_gcps(NULL, tex, photo, NULL, g, 8, &n) == ISSGEO_ERR_NULL_POINTER, "match NULL camera");
        CHECK(issgeo_match_gcps(cam, NULL, photo, NULL, g, 8, &n) == ISSGEO_ERR_NULL_POINTER, "match NULL texture");
        CHECK(issgeo_match_gcps(cam, tex, photo, NULL, NULL, 8, &n) == ISSGEO_ERR_NULL_POINTER, "match NULL out");
        CHECK(issgeo_match_gcps(cam, tex, NULL, NULL, g, 8, &n) == ISSGEO_ERR_NULL_POINTER, "match NULL photo");
        CHECK(issgeo_match_gcps(cam, tex, "/nonexistent/p.jpg", NULL, g, 8, &n) == ISSGEO_ERR_IO, "match missing photo");
        CHECK(strstr(issgeo_last_error_message(), "/nonexistent/p.jpg") != NULL, "message names the photo");
        CHECK(issgeo_match_gcps(cam, tex, tle_dir, NULL, g, 8, &n) != ISSGEO_OK, "a folder is not a photo");
        CHECK(n == 777, "count untouched before matching");
        for (int i = 0; i < 3; i++) {
            g[i].id = i;
            g[i].pixel = 10.0 + 100.0 * i;
            g[i].line = 20.0 + 50.0 * (i % 2);
            g[i].x = 5.0 + i;
            g[i].y = 40.0 + 0.5 * i;
            g[i].z = 0.0;
        }
        CHECK(issgeo_georef_write(photo, g, 3, 0.0, "/tmp/issgeo_never.tif") == ISSGEO_ERR_INVALID_ARGUMENT,
              "3 GCPs are too few");
        CHECK(strstr(issgeo_last_error_message(), "too_few_gcps") != NULL, "reason code in the message");
        CHECK(issgeo_georef_write(photo, NULL, 3, 0.0, "/tmp/issgeo_never.tif") == ISSGEO_ERR_NULL_POINTER, "NULL gcps");
        CHECK(issgeo_georef_write(NULL, g, 3, 0.0, "/tmp/issgeo_never.tif") == ISSGEO_ERR_NULL_POINTER, "NULL photo");
        CHECK(issgeo_georef_write(photo, g, 3, 0.0, NULL) == ISSGEO_ERR_NULL_POINTER, "NULL output");
        FILE *never = fopen("/tmp/issgeo_never.tif", "rb");
        CHECK(never == NULL, "no output written on failure");
        if (never) fclose(never);
    }

    /* The pipeline: error paths and a cancel at the first report. */
    {
        IssgeoRunSummary rs = {5, 5, 5, 5, 5};
        CHECK(issgeo_pipeline_run(NULL, 0, NULL, NULL, &rs) == ISSGEO_ERR_NULL_POINTER, "run NULL");
        CHECK(issgeo_pipeline_run("/nonexistent/issgeo/exp", 0, NULL, NULL, &rs) == ISSGEO_ERR_IO, "run missing");
        CHECK(issgeo_pipeline_run(bad_utf8[0], 0, NULL, NULL, &rs) == ISSGEO_ERR_UTF8, "run bad UTF-8");
        CHECK(issgeo_pipeline_run(exp_dir, 0, stop_at_once, NULL, &rs) == ISSGEO_ERR_CANCELLED, "run cancelled");
        CHECK(strstr(issgeo_last_error_message(), "cancelled") != NULL, "cancel message");
        CHECK(rs.frames == 5, "summary untouched");
    }

    /* No panic reaches C. */
    CHECK(issgeo_debug_force_panic() == ISSGEO_ERR_PANIC, "panic status");
    CHECK(strstr(issgeo_last_error_message(), "internal error") != NULL, "panic message");
    CHECK(issgeo_ephemeris_count(eph, &count) == ISSGEO_OK && strlen(issgeo_last_error_message()) == 0,
          "library usable after a panic; message cleared on success");

    free(lat);
    free(lon);
    free(img);
    free(img1);
    issgeo_texture_free(tex);
    issgeo_camera_free(cam);
    issgeo_ephemeris_free(eph);
    issgeo_texture_free(NULL);
    issgeo_camera_free(NULL);
    issgeo_ephemeris_free(NULL);

    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("all C API checks passed\n");
    return 0;
}
