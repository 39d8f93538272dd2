/* The pipeline from C: issgeo_pipeline_run on an experiment folder with a
 * GDALProgressFunc-shaped callback, its error paths, and cancellation.
 * Usage: pipeline_run EXPERIMENT_DIR */
#include <stdio.h>
#include <string.h>

#include "issgeo.h"

static int failures = 0;
#define CHECK(cond, ...)                                   \
    do {                                                   \
        if (!(cond)) {                                     \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__); \
            fprintf(stderr, __VA_ARGS__);                  \
            fprintf(stderr, " [%s]\n", issgeo_last_error_message()); \
            failures++;                                    \
        }                                                  \
    } while (0)

typedef struct {
    int calls;
    int stop_at; /* cancel on this call (0 = never) */
    double last;
    int monotonic;
} Progress;

static int on_progress(double complete, const char *message, void *arg) {
    Progress *p = (Progress *)arg;
    p->calls++;
    if (complete < p->last - 1e-12 || complete < 0.0 || complete > 1.0 || message == NULL) p->monotonic = 0;
    p->last = complete;
    return p->stop_at == 0 || p->calls < p->stop_at;
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s EXPERIMENT_DIR\n", argv[0]);
        return 2;
    }
    IssgeoRunSummary s = {99, 99, 99, 99, 99};
    CHECK(issgeo_pipeline_run(NULL, 0, NULL, NULL, &s) == ISSGEO_ERR_NULL_POINTER, "NULL experiment");
    CHECK(s.frames == 99, "summary untouched on failure");
    CHECK(issgeo_pipeline_run("/nonexistent/exp", 0, NULL, NULL, &s) == ISSGEO_ERR_IO, "missing experiment");
    CHECK(strstr(issgeo_last_error_message(), "/nonexistent/exp") != NULL, "message names the path");
    const char bad_utf8[] = {'/', 't', 'm', 'p', '/', (char)0xff, 0};
    CHECK(issgeo_pipeline_run(bad_utf8, 0, NULL, NULL, &s) == ISSGEO_ERR_UTF8, "bad UTF-8");

    /* A whole run with progress. */
    Progress p = {0, 0, 0.0, 1};
    CHECK(issgeo_pipeline_run(argv[1], 0, on_progress, &p, &s) == ISSGEO_OK, "run");
    CHECK(s.frames == 2 && s.ok == 2 && s.rejected == 0, "summary %u frames %u ok %u rejected", s.frames, s.ok, s.rejected);
    CHECK(p.calls >= 6 && p.monotonic && p.last == 1.0, "progress: %d calls, monotonic %d, last %g", p.calls, p.monotonic, p.last);

    /* Cancelled on the third report of a forced rerun. */
    Progress c = {0, 3, 0.0, 1};
    IssgeoRunSummary untouched = {7, 7, 7, 7, 7};
    CHECK(issgeo_pipeline_run(argv[1], 1, on_progress, &c, &untouched) == ISSGEO_ERR_CANCELLED, "cancel");
    CHECK(strstr(issgeo_last_error_message(), "cancelled") != NULL, "cancel message");
    CHECK(c.calls == 3 && untouched.frames == 7, "stopped at once (%d calls), summary untouched", c.calls);

    /* Up to date: a rerun without force and without callback is quick and fine. */
    CHECK(issgeo_pipeline_run(argv[1], 0, NULL, NULL, NULL) == ISSGEO_OK, "rerun, no callback, no summary");

    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("pipeline C API checks passed (%d progress calls)\n", p.calls);
    return 0;
}
