/*
 * georef_gdal: warp a photo to EPSG:4326 with GDAL's own warper, driven by
 * issgeo's thin-plate spline through GCPs (issgeo_tps_gdal_transform has the
 * signature of GDALTransformerFunc). This is what a GDAL or QGIS plugin does.
 *
 *   georef_gdal PHOTO GCPS.csv OUT.tif
 *
 * GCPS.csv: one GCP per line, "pixel,line,lon,lat" (pixel centres at +0.5,
 * degrees); lines starting with '#' or a letter are skipped.
 *
 * Build: cc georef_gdal.c $(pkg-config --cflags --libs gdal) \
 *           -I include -L target/release -lissgeo -lm
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <ctype.h>

#include <gdal.h>
#include <gdal_alg.h>
#include <gdalwarper.h>
#include <ogr_srs_api.h>
#include <cpl_conv.h>
#include <cpl_string.h>

#include "issgeo.h"

/* Destination pixel/line <-> source pixel/line, through the output
 * geotransform and issgeo's spline (GDAL warps with such a transformer). */
typedef struct {
    IssgeoTps *tps;
    double gt[6]; /* north-up: gt[2] = gt[4] = 0 */
} Chain;

static int chain_transform(void *arg, int dst_to_src, int n, double *x, double *y, double *z, int *ok) {
    Chain *c = (Chain *)arg;
    if (dst_to_src) {
        for (int i = 0; i < n; i++) {
            x[i] = c->gt[0] + x[i] * c->gt[1];
            y[i] = c->gt[3] + y[i] * c->gt[5];
        }
        return issgeo_tps_gdal_transform(c->tps, 1, n, x, y, z, ok);
    }
    int r = issgeo_tps_gdal_transform(c->tps, 0, n, x, y, z, ok);
    for (int i = 0; i < n; i++) {
        x[i] = (x[i] - c->gt[0]) / c->gt[1];
        y[i] = (y[i] - c->gt[3]) / c->gt[5];
    }
    return r;
}

static int fail(const char *what) {
    fprintf(stderr, "georef_gdal: %s\n", what);
    return 1;
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: %s PHOTO GCPS.csv OUT.tif\n", argv[0]);
        return 2;
    }
    /* GCPs. */
    FILE *f = fopen(argv[2], "r");
    if (!f) return fail("cannot open the GCP file");
    size_t cap = 256, n = 0;
    IssgeoGcp *g = malloc(cap * sizeof *g);
    char line[512];
    while (g && fgets(line, sizeof line, f)) {
        if (line[0] == '#' || isalpha((unsigned char)line[0])) continue;
        IssgeoGcp p = {0};
        if (sscanf(line, "%lf,%lf,%lf,%lf", &p.pixel, &p.line, &p.x, &p.y) != 4) continue;
        if (n == cap) {
            cap *= 2;
            IssgeoGcp *bigger = realloc(g, cap * sizeof *g);
            if (!bigger) break;
            g = bigger;
        }
        p.id = (int64_t)n;
        g[n++] = p;
    }
    fclose(f);
    if (!g) return fail("out of memory");
    Chain chain = {0};
    if (issgeo_tps_new(g, n, 0.0, &chain.tps) != ISSGEO_OK) {
        fprintf(stderr, "georef_gdal: %s\n", issgeo_last_error_message());
        free(g);
        return 1;
    }
    free(g);

    GDALAllRegister();
    GDALDatasetH src = GDALOpen(argv[1], GA_ReadOnly);
    if (!src) {
        issgeo_tps_free(chain.tps);
        return fail("GDAL cannot open the photo");
    }
    /* Output grid suggested by GDAL from issgeo's forward spline. */
    int w = 0, h = 0;
    if (GDALSuggestedWarpOutput(src, issgeo_tps_gdal_transform, chain.tps, chain.gt, &w, &h) != CE_None) {
        GDALClose(src);
        issgeo_tps_free(chain.tps);
        return fail("GDALSuggestedWarpOutput failed");
    }
    int bands = GDALGetRasterCount(src);
    GDALDriverH gtiff = GDALGetDriverByName("GTiff");
    char **co = CSLSetNameValue(NULL, "COMPRESS", "DEFLATE");
    co = CSLSetNameValue(co, "TILED", "YES");
    /* Write to a temporary name and rename: never a half-written output. */
    size_t len = strlen(argv[3]);
    char *tmp = malloc(len + 5);
    if (!tmp) return fail("out of memory");
    memcpy(tmp, argv[3], len);
    memcpy(tmp + len, ".tmp", 5);
    GDALDatasetH dst = GDALCreate(gtiff, tmp, w, h, bands + 1, GDT_Byte, co);
    CSLDestroy(co);
    if (!dst) {
        GDALClose(src);
        issgeo_tps_free(chain.tps);
        free(tmp);
        return fail("cannot create the output");
    }
    GDALSetGeoTransform(dst, chain.gt);
    OGRSpatialReferenceH srs = OSRNewSpatialReference(NULL);
    OSRImportFromEPSG(srs, 4326);
    char *wkt = NULL;
    OSRExportToWkt(srs, &wkt);
    GDALSetProjection(dst, wkt);
    CPLFree(wkt);
    OSRDestroySpatialReference(srs);
    GDALSetRasterColorInterpretation(GDALGetRasterBand(dst, bands + 1), GCI_AlphaBand);

    GDALWarpOptions *wo = GDALCreateWarpOptions();
    wo->hSrcDS = src;
    wo->hDstDS = dst;
    wo->nBandCount = bands;
    wo->panSrcBands = CPLMalloc(sizeof(int) * bands);
    wo->panDstBands = CPLMalloc(sizeof(int) * bands);
    for (int b = 0; b < bands; b++) wo->panSrcBands[b] = wo->panDstBands[b] = b + 1;
    wo->nDstAlphaBand = bands + 1;
    wo->eResampleAlg = GRA_Bilinear;
    wo->pfnTransformer = chain_transform;
    wo->pTransformerArg = &chain;
    GDALWarpOperationH op = GDALCreateWarpOperation(wo);
    CPLErr err = op ? GDALChunkAndWarpImage(op, 0, 0, w, h) : CE_Failure;
    if (op) GDALDestroyWarpOperation(op);
    GDALDestroyWarpOptions(wo);
    GDALClose(dst);
    GDALClose(src);
    issgeo_tps_free(chain.tps);
    if (err != CE_None || rename(tmp, argv[3]) != 0) {
        remove(tmp);
        free(tmp);
        return fail("the warp failed");
    }
    free(tmp);
    printf("wrote %s (%d x %d px, %.6g deg/px)\n", argv[3], w, h, chain.gt[1]);
    return 0;
}
