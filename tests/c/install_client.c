/* A client of an installed libissgeo, built only with pkg-config flags.
 * usage: install_client EXPECTED_VERSION
 * Checks the version and one failing call (status, message, out-parameter
 * untouched); exit status 0 when every check passes. */
#include <stdio.h>
#include <string.h>
#include <issgeo.h>

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s EXPECTED_VERSION\n", argv[0]);
        return 2;
    }
    int failures = 0;
    const char *v = issgeo_version();
    printf("issgeo %s\n", v);
    if (strcmp(v, argv[1]) != 0) {
        fprintf(stderr, "FAIL: version %s, expected %s\n", v, argv[1]);
        failures++;
    }
    const char *missing[] = {"/nonexistent/issgeo-install/tle"};
    IssgeoEphemeris *eph = NULL;
    int32_t st = issgeo_ephemeris_load(missing, 1, &eph);
    const char *msg = issgeo_last_error_message();
    printf("failing call: %s: %s\n", issgeo_status_string(st), msg);
    if (st != ISSGEO_ERR_IO || eph != NULL) {
        fprintf(stderr, "FAIL: status %d (%s), expected ISSGEO_ERR_IO, out %p\n", st,
                issgeo_status_string(st), (void *)eph);
        failures++;
    }
    if (strstr(msg, "/nonexistent/issgeo-install/tle") == NULL) {
        fprintf(stderr, "FAIL: the message does not name the path: %s\n", msg);
        failures++;
    }
    issgeo_ephemeris_free(eph);
    if (failures == 0)
        printf("install client checks passed\n");
    return failures ? 1 : 0;
}
