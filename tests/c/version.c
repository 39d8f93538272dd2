/* Smallest C client of libissgeo: prints the library version. */
#include <stdio.h>
#include <string.h>
#include "issgeo.h"

int main(void) {
    const char *v = issgeo_version();
    if (v == NULL || strlen(v) == 0) {
        fprintf(stderr, "empty version\n");
        return 1;
    }
    printf("%s\n", v);
    return 0;
}
