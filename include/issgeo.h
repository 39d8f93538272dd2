/* issgeo C API. Generated from ffi/ (see ffi/src/lib.rs); grows with the engine. */
#ifndef ISSGEO_H
#define ISSGEO_H

#ifdef __cplusplus
extern "C" {
#endif

/* The library version as a NUL-terminated UTF-8 string. Static: do not free. */
const char *issgeo_version(void);

#ifdef __cplusplus
}
#endif

#endif /* ISSGEO_H */
