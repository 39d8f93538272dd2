# Build and install libissgeo, the C API of issgeo (crate issgeo-ffi in ffi/).
#
#   make                                 cargo build --release -p issgeo-ffi
#   make install PREFIX=/usr/local       header, shared + static library, pkg-config file
#   make install-strip PREFIX=...        the same, libraries without debug info
#   make uninstall PREFIX=...            removes exactly the installed files
#
# DESTDIR is honoured (staged installs for packaging): files go to
# $(DESTDIR)$(PREFIX)/..., while issgeo.pc names $(PREFIX) itself.
# Installed:
#   $(INCLUDEDIR)/issgeo.h
#   $(LIBDIR)/libissgeo.so, $(LIBDIR)/libissgeo.a
#   $(PKGCONFIGDIR)/issgeo.pc     (from ffi/issgeo.pc.in)

PREFIX ?= /usr/local
LIBDIR ?= $(PREFIX)/lib
INCLUDEDIR ?= $(PREFIX)/include
PKGCONFIGDIR ?= $(LIBDIR)/pkgconfig
DESTDIR ?=

CARGO ?= cargo
INSTALL ?= install
STRIP ?= strip

# Static link flags of libissgeo.a beyond GDAL (which comes through
# Requires.private): from `cargo rustc -p issgeo-ffi --release --crate-type
# staticlib -- --print native-static-libs`, plus the C++ runtime GDAL needs.
# Keep in step with static_link_flags() in tests/c_abi.rs.
LIBS_PRIVATE := -lstdc++ -lgcc_s -lutil -lrt -lpthread -lm -ldl -lc

# The version of the workspace (root Cargo.toml, [workspace.package]).
VERSION := $(shell sed -n '/^\[workspace\.package\]/,/^\[/s/^version *= *"\([^"]*\)".*/\1/p' Cargo.toml)
URL := $(shell sed -n '/^\[workspace\.package\]/,/^\[/s/^repository *= *"\([^"]*\)".*/\1/p' Cargo.toml)

# Where cargo puts the libraries: CARGO_TARGET_DIR, else what cargo itself
# reports (it honours .cargo/config.toml). Evaluated only when used.
TARGET_DIR = $(or $(CARGO_TARGET_DIR),$(shell $(CARGO) metadata --format-version 1 --no-deps | sed -n 's/.*"target_directory":"\([^"]*\)".*/\1/p'))
BUILT = $(TARGET_DIR)/release

# issgeo.pc paths relative to ${prefix} when they lie under it.
PC_LIBDIR = $(patsubst $(PREFIX)/%,$${prefix}/%,$(LIBDIR))
PC_INCLUDEDIR = $(patsubst $(PREFIX)/%,$${prefix}/%,$(INCLUDEDIR))

.PHONY: all build install install-strip uninstall

all: build

build:
	$(CARGO) build --release -p issgeo-ffi

install: build
	@test -n "$(VERSION)" || { echo "cannot read the version from Cargo.toml" >&2; exit 1; }
	$(INSTALL) -d "$(DESTDIR)$(INCLUDEDIR)" "$(DESTDIR)$(LIBDIR)" "$(DESTDIR)$(PKGCONFIGDIR)"
	$(INSTALL) -m 644 include/issgeo.h "$(DESTDIR)$(INCLUDEDIR)/issgeo.h"
	$(INSTALL) -m 755 "$(BUILT)/libissgeo.so" "$(DESTDIR)$(LIBDIR)/libissgeo.so"
	$(INSTALL) -m 644 "$(BUILT)/libissgeo.a" "$(DESTDIR)$(LIBDIR)/libissgeo.a"
	sed -e 's|@PREFIX@|$(PREFIX)|g' \
	    -e 's|@LIBDIR@|$(PC_LIBDIR)|g' \
	    -e 's|@INCLUDEDIR@|$(PC_INCLUDEDIR)|g' \
	    -e 's|@VERSION@|$(VERSION)|g' \
	    -e 's|@URL@|$(URL)|g' \
	    -e 's|@LIBS_PRIVATE@|$(LIBS_PRIVATE)|g' \
	    ffi/issgeo.pc.in > "$(DESTDIR)$(PKGCONFIGDIR)/issgeo.pc.tmp"
	mv "$(DESTDIR)$(PKGCONFIGDIR)/issgeo.pc.tmp" "$(DESTDIR)$(PKGCONFIGDIR)/issgeo.pc"

# The release profile keeps line tables for backtraces; most of the
# libraries' size is that debug information.
install-strip: install
	$(STRIP) --strip-debug "$(DESTDIR)$(LIBDIR)/libissgeo.so" "$(DESTDIR)$(LIBDIR)/libissgeo.a"

uninstall:
	rm -f "$(DESTDIR)$(INCLUDEDIR)/issgeo.h" \
	      "$(DESTDIR)$(LIBDIR)/libissgeo.so" \
	      "$(DESTDIR)$(LIBDIR)/libissgeo.a" \
	      "$(DESTDIR)$(PKGCONFIGDIR)/issgeo.pc"
	-rmdir "$(DESTDIR)$(PKGCONFIGDIR)" 2>/dev/null || true
