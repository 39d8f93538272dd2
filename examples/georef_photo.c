/*
 * georef_photo: georeference one ISS night photo with libissgeo alone.
 *
 *   georef_photo PHOTO TLE_FILE_OR_DIR TEXTURE YAW_DEG PITCH_DEG ROLL_DEG OUT.tif
 *
 * The photo's EXIF gives its time and lens; the TLE the ISS position; the
 * pointing (North mode, degrees; e.g. from `issgeo orient`) places the
 * camera; issgeo renders the synthetic view over TEXTURE, matches the photo
 * to it (DISK + LightGlue on the CPU), turns the matches into GCPs and
 * warps the photo with a thin-plate spline into an EPSG:4326 GeoTIFF.
 *
 * Build: cc georef_photo.c -I include -L target/release -lissgeo -lm
 */
#include <stdio.h>
#include <stdlib.h>

#include "issgeo.h"

static int fail(const char *what) {
    fprintf(stderr, "georef_photo: %s: %s\n", what, issgeo_last_error_message());
    return 1;
}

int main(int argc, char **argv) {
    if (argc != 8) {
        fprintf(stderr, "usage: %s PHOTO TLE TEXTURE YAW PITCH ROLL OUT.tif\n", argv[0]);
        return 2;
    }
    const char *photo = argv[1], *tle = argv[2], *texture = argv[3], *out = argv[7];
    int rc = 1;
    IssgeoEphemeris *eph = NULL;
    IssgeoCamera *cam = NULL;
    IssgeoTexture *tex = NULL;
    IssgeoGcp *gcps = NULL;

    IssgeoIntrinsics k;
    double t;
    IssgeoIssState s;
    if (issgeo_photo_intrinsics(photo, NULL, &k, &t) != ISSGEO_OK) { rc = fail("EXIF"); goto done; }
    if (issgeo_ephemeris_load(&tle, 1, &eph) != ISSGEO_OK) { rc = fail("TLE"); goto done; }
    if (issgeo_ephemeris_state(eph, t, 3.0, ISSGEO_EARTH_WGS84, &s) != ISSGEO_OK) { rc = fail("orbit"); goto done; }
    IssgeoPointing p = {atof(argv[4]), atof(argv[5]), atof(argv[6]), ISSGEO_MODE_NORTH};
    if (issgeo_camera_new(&k, &s, &p, ISSGEO_EARTH_WGS84, &cam) != ISSGEO_OK) { rc = fail("camera"); goto done; }
    if (issgeo_texture_load(texture, &tex) != ISSGEO_OK) { rc = fail("texture"); goto done; }

    size_t capacity = 2048, n = 0;
    gcps = malloc(capacity * sizeof *gcps);
    if (!gcps) goto done;
    int32_t st = issgeo_match_gcps(cam, tex, photo, NULL, gcps, capacity, &n);
    if (st == ISSGEO_ERR_BUFFER_TOO_SMALL) { /* n says how many: make room, match again */
        IssgeoGcp *bigger = realloc(gcps, n * sizeof *gcps);
        if (!bigger) goto done;
        gcps = bigger;
        capacity = n;
        st = issgeo_match_gcps(cam, tex, photo, NULL, gcps, capacity, &n);
    }
    if (st != ISSGEO_OK) { rc = fail("matching"); goto done; }
    printf("%zu GCPs from the matches\n", n);
    if (issgeo_georef_write(photo, gcps, n, 0.0, out) != ISSGEO_OK) { rc = fail("georeferencing"); goto done; }
    printf("wrote %s\n", out);
    rc = 0;
done:
    free(gcps);
    issgeo_texture_free(tex);
    issgeo_camera_free(cam);
    issgeo_ephemeris_free(eph);
    return rc;
}
