# tofmosaic - one non-recursive Makefile.
#
#   make                 build tofmosaicd, tofmosaic and the module library
#   make demo            install what is missing, build, run one simulated scan
#   make check           install what is missing, build, run every test (plain and ASan/UBSan)
#   make bench           the figures of ARCHITECTURE.md's targets
#   make SANITIZE=1      build with ASan and UBSan (into build/san)
#   make fuzz            libFuzzer targets with clang, each for FUZZ_SECONDS
#   make soak            SOAK_SCANS (1000) scans through the running daemon: RSS, fds, threads
#   make install         binaries, conf/ and systemd files under DESTDIR/PREFIX
#   make check-package   the Debian package built, installed in a fresh Debian 12 root, purged (root)
#   make check-arm64     the arm64 package cross-built, its unit tests run under qemu (root)
#   make check-e57       scans exported to E57 (tools/tofmosaic-e57), read back by an independent reader
#   make lcmtypes-python / lcmtypes-java   LCM bindings for subscribers and lcm-spy
#
# JOBS=N sets the parallel jobs of the demo and check builds (default: the
# cores). V=1 shows every command. CROSS_COMPILE=aarch64-linux-gnu- cross-builds
# (point PKG_CONFIG_PATH or PKG_CONFIG at the target's .pc files).

VERSION      := 0.1.0
PREFIX       ?= /usr/local
BINDIR       ?= $(PREFIX)/bin
# /etc whatever PREFIX: the programs read their config there (include/tofmosaic/common/config.h)
SYSCONFDIR   ?= /etc
DESTDIR      ?=
CROSS_COMPILE ?=
CC           := $(CROSS_COMPILE)gcc
CXX          := $(CROSS_COMPILE)g++
# what runs on the build machine itself (the views' colour table), cross or not
HOST_CXX     ?= g++
HOST_PKG_CONFIG ?= pkg-config
AR           := $(CROSS_COMPILE)ar
PKG_CONFIG   ?= pkg-config
LCM_GEN      ?= lcm-gen
JOBS         ?= $(shell nproc 2>/dev/null || echo 1)

ifeq ($(FUZZ),1)
CC           := clang
CXX          := clang++
O            ?= build/libfuzzer
SAN_FLAGS    := -fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
else ifeq ($(SANITIZE),1)
O            ?= build/san
SAN_FLAGS    := -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined
# line tables only: a report's stack still names file and line, and the
# instrumented C++ (Eigen, OpenCV) compiles a third faster than with -g
OPT          ?= -O2 -g1
else
O            ?= build
SAN_FLAGS    :=
endif

ifeq ($(V),1)
Q :=
quiet = @:
else
Q := @
quiet = @printf '  %-6s %s\n'
endif

# Libraries. Each query runs once, at its first use, and is kept: not at
# parse time, so that a Makefile parsed before tools/install-deps ran (make
# demo, make check) does not freeze empty flags, and not once per compile.
# A package pkg-config cannot find stops the build, naming it.
once = $(eval $(1) := $(2))$($(1))
PKGS          = lcm inih jansson libsystemd zlib libpng libmodbus libusb-1.0 libcrypto $(GPIOD_PKG)
# libgpiod: the v1 API (1.6, Debian 12) or the request API (2.x, Debian 13),
# told apart here; src/common/gpio_gpiod1.c or gpio_gpiod2.c compiles. Without
# it the GPIO seam has only its fake chip.
GPIOD_API     = $(call once,GPIOD_API,$(shell $(PKG_CONFIG) --atleast-version=2 libgpiod 2>/dev/null && echo 2 || \
                  { $(PKG_CONFIG) --exists libgpiod 2>/dev/null && echo 1; }))
GPIOD_PKG     = $(if $(GPIOD_API),libgpiod)
PKG_MISSING   = $(call once,PKG_MISSING,$(strip $(foreach p,$(PKGS),$(if $(shell $(PKG_CONFIG) --exists $(p) 2>/dev/null && echo y),,$(p)))))
pkg_checked   = $(if $(PKG_MISSING),$(error pkg-config finds no $(PKG_MISSING): run `make deps` (tools/install-deps) or set PKG_CONFIG_PATH))
PKG_CFLAGS    = $(call once,PKG_CFLAGS,$(pkg_checked)$(shell $(PKG_CONFIG) --cflags $(PKGS)))
PKG_LIBS      = $(call once,PKG_LIBS,$(pkg_checked)$(shell $(PKG_CONFIG) --libs $(PKGS)))
# Debian's split OpenCV -dev packages (what a capture box can afford) ship no
# opencv4.pc; only the whole libopencv-dev does. Use it when it is there.
# No imgcodecs: it links ~140 shared libraries (GDAL, GDCM, codecs), over a
# third of the daemon's RSS; PNG goes through libpng (src/store/png16.c).
OPENCV_MODULES = features2d imgproc core
OPENCV_CFLAGS = $(call once,OPENCV_CFLAGS,$(shell $(PKG_CONFIG) --cflags opencv4 2>/dev/null || echo -I/usr/include/opencv4))
OPENCV_LIBS   = $(addprefix -lopencv_,$(OPENCV_MODULES))
EIGEN_CFLAGS  = $(call once,EIGEN_CFLAGS,$(shell $(PKG_CONFIG) --cflags eigen3 2>/dev/null || echo -I/usr/include/eigen3))

WARN      := -Wall -Wextra -Wshadow -Wpointer-arith -Wcast-align -Wwrite-strings \
             -Wformat=2 -Wundef -Wvla -Wno-unused-parameter
CWARN     := $(WARN) -Wstrict-prototypes -Wmissing-prototypes -Wold-style-definition -Werror=incompatible-pointer-types
OPT       ?= -O2 -g
CPPFLAGS  += -Iinclude -Isrc -I$(O)/gen -D_GNU_SOURCE -DTM_VERSION='"$(VERSION)"' -MMD -MP \
             $(if $(GPIOD_API),-DTM_LIBGPIOD_API=$(GPIOD_API))
CFLAGS    ?=
CXXFLAGS  ?=
ALL_CFLAGS   = -std=c11 $(OPT) $(CWARN) $(SAN_FLAGS) $(PKG_CFLAGS) $(CFLAGS)
ALL_CXXFLAGS = -std=c++17 $(OPT) $(WARN) $(SAN_FLAGS) $(PKG_CFLAGS) $(OPENCV_CFLAGS) $(EIGEN_CFLAGS) $(CXXFLAGS)
LDLIBS_ALL   = $(PKG_LIBS) $(OPENCV_LIBS) -lm -lpthread -ldl
ALL_LDFLAGS  = $(SAN_FLAGS) $(LDFLAGS)

# --- sources ------------------------------------------------------------
LCM_TYPES  := $(wildcard lcmtypes/*.lcm)
GEN_C      := $(patsubst lcmtypes/%.lcm,$(O)/gen/tofmosaic_%.c,$(LCM_TYPES))
GEN_STAMP  := $(O)/gen/.stamp

# The daemon's main and the CLI (one file per subcommand) are programs; every
# other module goes into the library that the programs and tests link.
CLI_SRCS   := $(wildcard src/cli/*.c)
MAIN_SRCS  := src/daemon/main.c $(CLI_SRCS)
LIB_C      := $(filter-out $(MAIN_SRCS),$(wildcard src/*/*.c))
LIB_CXX    := $(wildcard src/*/*.cpp)
LIB_OBJS   := $(LIB_C:%.c=$(O)/%.o) $(LIB_CXX:%.cpp=$(O)/%.o) $(GEN_C:%.c=%.o)
LIB        := $(O)/libtofmosaic.a

DAEMON     := $(O)/tofmosaicd
CLI        := $(O)/tofmosaic

UNIT_SRCS  := $(wildcard tests/unit/test_*.c tests/unit/test_*.cpp)
UNIT_BINS  := $(basename $(UNIT_SRCS:tests/unit/%=$(O)/tests/%))
TEST_HELPERS := $(wildcard tests/unit/helpers/*.c)
TEST_HELPER_OBJS := $(TEST_HELPERS:%.c=$(O)/%.o)
TOOL_SRCS  := $(wildcard tests/tools/*.c tests/tools/*.cpp)
TOOL_BINS  := $(basename $(TOOL_SRCS:tests/tools/%=$(O)/testtools/%))

FUZZ_SRCS  := $(wildcard tests/fuzz/fuzz_*.c)
FUZZ_NAMES := $(FUZZ_SRCS:tests/fuzz/fuzz_%.c=%)
REPLAY_BINS := $(FUZZ_NAMES:%=$(O)/fuzz/replay_%)
FUZZ_BINS  := $(FUZZ_NAMES:%=$(O)/fuzz/fuzz_%)
FUZZ_SECONDS ?= 60

ALL_OBJS   := $(LIB_OBJS) $(MAIN_SRCS:%.c=$(O)/%.o) $(addsuffix .o,$(basename $(UNIT_SRCS:%=$(O)/%))) $(TEST_HELPER_OBJS) \
              $(addsuffix .o,$(basename $(TOOL_SRCS:%=$(O)/%))) $(FUZZ_SRCS:%.c=$(O)/%.o) $(O)/tests/fuzz/replay_main.o

.PHONY: FORCE all deps demo demo-run check check-run check-package check-arm64 check-e57 tests bench bench-run install uninstall clean \
        lcmtypes-python lcmtypes-java spy-plugin fuzz fuzz-build fuzz-run replay-build soak soak-run
.DEFAULT_GOAL := all
# a recipe that fails leaves no half-written target for the next make to trust
.DELETE_ON_ERROR:

all: $(DAEMON) $(CLI) $(LIB)

# --- generated LCM bindings (never committed) -----------------------------
$(GEN_STAMP): $(LCM_TYPES)
	$(quiet) LCMGEN $(O)/gen
	$(Q)mkdir -p $(O)/gen
	$(Q)$(LCM_GEN) -c --c-cpath $(O)/gen --c-hpath $(O)/gen $(LCM_TYPES)
	$(Q)touch $@
$(GEN_C): $(GEN_STAMP)

# Everything that compiles may include a generated header.
$(ALL_OBJS): | $(GEN_STAMP)

# lcm-gen's C code copies an empty byte array (command_t's hmac with
# hmac_len 0) with memcpy(NULL, src, 0): undefined only on paper, so UBSan's
# nonnull check is off for the generated files alone.
GEN_SAN_FLAGS = $(SAN_FLAGS) $(if $(SAN_FLAGS),-fno-sanitize=nonnull-attribute)
$(O)/gen/%.o: $(O)/gen/%.c
	$(quiet) CC $<
	$(Q)$(CC) $(CPPFLAGS) -std=c11 $(OPT) $(GEN_SAN_FLAGS) $(PKG_CFLAGS) -w -c $< -o $@

$(O)/%.o: %.c
	$(quiet) CC $<
	$(Q)mkdir -p $(@D)
	$(Q)$(CC) $(CPPFLAGS) $(ALL_CFLAGS) -c $< -o $@

$(O)/%.o: %.cpp
	$(quiet) CXX $<
	$(Q)mkdir -p $(@D)
	$(Q)$(CXX) $(CPPFLAGS) $(ALL_CXXFLAGS) -c $< -o $@

# The programs read SYSCONFDIR/tofmosaic/tofmosaic.conf when no --config
# names a file (include/tofmosaic/common/config.h): the place make install puts it.
# A stamp holds the value, so that the files using it rebuild when it changes.
SYSCONF_STAMP := $(O)/gen/sysconfdir
SYSCONF_USERS := $(O)/src/daemon/main.o $(O)/src/cli/selftest.o $(O)/src/cli/keygen.o $(O)/src/cli/remote.o
$(SYSCONF_STAMP): FORCE
	$(Q)mkdir -p $(@D)
	$(Q)echo '$(SYSCONFDIR)' | cmp -s - $@ || echo '$(SYSCONFDIR)' >$@
$(SYSCONF_USERS): $(SYSCONF_STAMP)
$(SYSCONF_USERS): CPPFLAGS += -DTM_SYSCONFDIR='"$(SYSCONFDIR)"'
FORCE:

# The mosaic's rasteriser and fusion loops are a fifth faster at -O3 (inlined
# and unswitched per projection; no -ffast-math, so the same bits as -O2);
# an OPT of your own without -O2 is left as it is.
$(O)/src/vision/mosaic.o: OPT := $(patsubst -O2,-O3,$(OPT))

$(LIB): $(LIB_OBJS)
	$(quiet) AR $@
	$(Q)rm -f $@
	$(Q)$(AR) rcs $@ $^

# C programs linked with the C++ driver: the vision and codec modules need its runtime.
$(DAEMON): $(O)/src/daemon/main.o $(LIB)
	$(quiet) LINK $@
	$(Q)$(CXX) $(ALL_LDFLAGS) -o $@ $^ $(LDLIBS_ALL)

$(CLI): $(CLI_SRCS:%.c=$(O)/%.o) $(LIB)
	$(quiet) LINK $@
	$(Q)$(CXX) $(ALL_LDFLAGS) -o $@ $^ $(LDLIBS_ALL)

# --- tests ----------------------------------------------------------------
$(O)/tests/%: $(O)/tests/unit/%.o $(TEST_HELPER_OBJS) $(LIB)
	$(quiet) LINK $@
	$(Q)$(CXX) $(ALL_LDFLAGS) -o $@ $^ $(LDLIBS_ALL) $(shell $(PKG_CONFIG) --libs cmocka 2>/dev/null)

$(TOOL_BINS): $(O)/testtools/%: $(O)/tests/tools/%.o $(LIB)
	$(quiet) LINK $@
	$(Q)mkdir -p $(@D)
	$(Q)$(CXX) $(ALL_LDFLAGS) -o $@ $^ $(LDLIBS_ALL)

# The libmesasr stand-in (tests/standin): what the sr4k backend dlopens in
# the tests, and a second build that lacks SR_CoordTrfFlt (a missing symbol).
STANDIN_LIBS := $(O)/tests/libmesasr.so $(O)/tests/libmesasr_nocoord.so $(O)/tests/wallclock_shift.so
$(O)/tests/libmesasr.so: tests/standin/libmesasr_standin.c
	$(quiet) CCLD $@
	$(Q)mkdir -p $(@D)
	$(Q)$(CC) -std=gnu11 $(OPT) -Wall -Wextra -Wno-unused-parameter $(SAN_FLAGS) -fPIC -shared -o $@ $< -lm
$(O)/tests/libmesasr_nocoord.so: tests/standin/libmesasr_standin.c
	$(quiet) CCLD $@
	$(Q)mkdir -p $(@D)
	$(Q)$(CC) -std=gnu11 $(OPT) -Wall -Wextra -Wno-unused-parameter $(SAN_FLAGS) -DSTANDIN_WITHOUT_COORDTRF -fPIC -shared -o $@ $< -lm
# An LD_PRELOAD that moves one process's wall clock (clock_jump.sh); plain
# even in the ASan tree (a preloaded library must not need ASan's runtime).
$(O)/tests/wallclock_shift.so: tests/standin/wallclock_shift.c
	$(quiet) CCLD $@
	$(Q)mkdir -p $(@D)
	$(Q)$(CC) -std=gnu11 $(OPT) -Wall -Wextra -fPIC -shared -o $@ $< -ldl

tests: all $(UNIT_BINS) $(TOOL_BINS) $(STANDIN_LIBS) replay-build

# Each fuzz target also builds as a plain program that replays its corpus
# once: that is what `make check` runs under ASan/UBSan.
replay-build: $(REPLAY_BINS)
$(O)/fuzz/replay_%: $(O)/tests/fuzz/fuzz_%.o $(O)/tests/fuzz/replay_main.o $(LIB)
	$(quiet) LINK $@
	$(Q)mkdir -p $(@D)
	$(Q)$(CXX) $(ALL_LDFLAGS) -o $@ $^ $(LDLIBS_ALL)

$(O)/fuzz/fuzz_%: $(O)/tests/fuzz/fuzz_%.o $(LIB)
	$(quiet) LINK $@
	$(Q)mkdir -p $(@D)
	$(Q)$(CXX) $(ALL_LDFLAGS) -fsanitize=fuzzer -o $@ $^ $(LDLIBS_ALL)

deps:
	$(Q)tools/install-deps

# The README's two commands. Each installs what is missing first, then
# re-enters make so that the library flags are read after the install.
demo: deps
	$(Q)$(MAKE) --no-print-directory -j$(JOBS) all
	$(Q)$(MAKE) --no-print-directory demo-run

demo-run: all
	$(Q)tools/demo $(O)

check: deps
	$(Q)$(MAKE) --no-print-directory check-run

# the two trees: O, and the sanitizer's inside it (O=DIR puts both under
# DIR, and the tests run on those two, never on a stale build/)
check-run:
	$(Q)$(MAKE) --no-print-directory -j$(JOBS) tests
	$(Q)$(MAKE) --no-print-directory -j$(JOBS) SANITIZE=1 O=$(O)/san tests
	$(Q)tests/run $(O) $(O)/san

bench:
	$(Q)tools/install-deps --bench
	$(Q)$(MAKE) --no-print-directory bench-run

bench-run: tests
	$(Q)tools/bench $(O)

SOAK_SCANS ?= 1000
soak: deps
	$(Q)$(MAKE) --no-print-directory soak-run

soak-run: tests
	$(Q)tools/soak --scans $(SOAK_SCANS) --build $(O) --check

fuzz:
	$(Q)tools/install-deps --fuzz
	$(Q)$(MAKE) --no-print-directory FUZZ=1 fuzz-build
	$(Q)tools/fuzz build/libfuzzer $(FUZZ_SECONDS)

fuzz-build: $(FUZZ_BINS)

# --- LCM bindings for other languages, on demand --------------------------
lcmtypes-python: $(LCM_TYPES)
	$(quiet) LCMGEN $(O)/python
	$(Q)mkdir -p $(O)/python
	$(Q)$(LCM_GEN) -p --ppath $(O)/python $(LCM_TYPES)

LCM_JAR ?= /usr/share/java/lcm.jar
lcmtypes-java: $(O)/java/tofmosaic_types.jar
$(O)/java/tofmosaic_types.jar: $(LCM_TYPES)
	$(quiet) JAR $@
	$(Q)rm -rf $(O)/java && mkdir -p $(O)/java/src $(O)/java/classes
	$(Q)$(LCM_GEN) -j --jpath $(O)/java/src $(LCM_TYPES)
	$(Q)javac -nowarn -cp $(LCM_JAR) -d $(O)/java/classes $$(find $(O)/java/src -name '*.java')
	$(Q)jar cf $@ -C $(O)/java/classes .

# The lcm-spy views of frame_t, mosaic_t and status_t (tools/spy/): a jar
# lcm-spy finds on its class path beside the types jar. Its colour map is
# OpenCV's own, written by a host program at build time (turbo_lut.cpp).
SPY_JAVA := $(wildcard tools/spy/tofmosaic/spy/*.java)
spy-plugin: $(O)/java/tofmosaic_spy.jar
$(O)/spy/turbo.lut: tools/spy/turbo_lut.cpp
	$(quiet) LUT $@
	$(Q)mkdir -p $(O)/spy
	$(Q)$(HOST_CXX) -std=c++17 -O1 $$($(HOST_PKG_CONFIG) --cflags opencv4 2>/dev/null || echo -I/usr/include/opencv4) \
	  $< -o $(O)/spy/turbo_lut -lopencv_imgproc -lopencv_core
	$(Q)$(O)/spy/turbo_lut $@
$(O)/java/tofmosaic_spy.jar: $(SPY_JAVA) $(O)/spy/turbo.lut $(O)/java/tofmosaic_types.jar
	$(quiet) JAR $@
	$(Q)rm -rf $(O)/spy/classes && mkdir -p $(O)/spy/classes/tofmosaic/spy
	$(Q)javac -nowarn -Xlint:-options --release 11 -cp $(LCM_JAR):$(O)/java/tofmosaic_types.jar \
	  -d $(O)/spy/classes $(SPY_JAVA)
	$(Q)cp $(O)/spy/turbo.lut $(O)/spy/classes/tofmosaic/spy/
	$(Q)jar cf $@ -C $(O)/spy/classes .

# conf/tofmosaic.conf is the config table printed at its defaults; after a
# change to the table, `make conf` rewrites it (test_config checks they agree).
.PHONY: conf
conf: $(DAEMON)
	$(Q)$(DAEMON) --print-default-config >conf/tofmosaic.conf

# --- install ----------------------------------------------------------------
# systemd, udev, sysctl and sysusers read PREFIX/lib/... for PREFIX /usr and
# /usr/local alike. The unit is written with BINDIR and SYSCONFDIR in place
# of its /usr/local paths. A config already installed is the operator's: it
# is kept, and the new one goes beside it as .new. After a real install:
#   systemd-sysusers; udevadm control --reload; udevadm trigger
#   sysctl --system; systemctl daemon-reload; systemctl enable --now tofmosaicd
UNITDIR      ?= $(PREFIX)/lib/systemd/system
UDEVRULESDIR ?= $(PREFIX)/lib/udev/rules.d
SYSCTLDIR    ?= $(PREFIX)/lib/sysctl.d
SYSUSERSDIR  ?= $(PREFIX)/lib/sysusers.d
SD_FILES     := $(UNITDIR)/tofmosaicd.service $(UDEVRULESDIR)/70-tofmosaic.rules \
                $(SYSCTLDIR)/60-tofmosaic-lcm.conf $(SYSUSERSDIR)/tofmosaic.conf

install: all
	install -d $(DESTDIR)$(BINDIR) $(DESTDIR)$(SYSCONFDIR)/tofmosaic $(DESTDIR)$(UNITDIR) \
	  $(DESTDIR)$(UDEVRULESDIR) $(DESTDIR)$(SYSCTLDIR) $(DESTDIR)$(SYSUSERSDIR)
	install -m 0755 $(DAEMON) $(CLI) $(DESTDIR)$(BINDIR)/
	install -m 0755 tools/tofmosaic-e57 $(DESTDIR)$(BINDIR)/
	install -d $(DESTDIR)$(PREFIX)/lib/tofmosaic
	install -m 0755 tools/py-venv $(DESTDIR)$(PREFIX)/lib/tofmosaic/
	install -m 0644 tools/e57_write.py tools/e57-requirements.txt $(DESTDIR)$(PREFIX)/lib/tofmosaic/
	for f in conf/*.conf; do \
	  t=$(DESTDIR)$(SYSCONFDIR)/tofmosaic/$${f##*/}; \
	  if [ -e "$$t" ] && ! cmp -s "$$f" "$$t"; then \
	    install -m 0644 "$$f" "$$t.new" && echo "install: kept $$t, the new one is $$t.new"; \
	  else install -m 0644 "$$f" "$$t"; fi; \
	done
	sed -e 's|/usr/local/bin/|$(BINDIR)/|g' -e 's|/usr/local/etc/|$(SYSCONFDIR)/|g' \
	  systemd/tofmosaicd.service >$(DESTDIR)$(UNITDIR)/tofmosaicd.service
	chmod 0644 $(DESTDIR)$(UNITDIR)/tofmosaicd.service
	install -m 0644 systemd/udev/70-tofmosaic.rules $(DESTDIR)$(UDEVRULESDIR)/
	install -m 0644 systemd/sysctl.d/60-tofmosaic-lcm.conf $(DESTDIR)$(SYSCTLDIR)/
	install -m 0644 systemd/sysusers.d/tofmosaic.conf $(DESTDIR)$(SYSUSERSDIR)/

# The config and the scans (/var/lib/tofmosaic) are the operator's: kept.
uninstall:
	rm -f $(DESTDIR)$(BINDIR)/tofmosaicd $(DESTDIR)$(BINDIR)/tofmosaic $(DESTDIR)$(BINDIR)/tofmosaic-e57 \
	  $(addprefix $(DESTDIR),$(SD_FILES))
	rm -rf $(DESTDIR)$(PREFIX)/lib/tofmosaic

# Outside make check: it needs root, Debian's archive and a fresh root.
check-package:
	$(Q)tests/package/install_fresh_root.sh $(O)/package

# Outside make check: root, a cross root of ~400 MB of arm64 packages (kept
# in ~/.cache/fresh-debian after the first run) and a cross build.
check-arm64:
	$(Q)tests/arm64/run.sh $(O)/arm64

# Outside make check: the pinned E57 libraries come from PyPI (tools/py-venv).
check-e57: all
	$(Q)tests/e57/run.sh $(O)

clean:
	rm -rf build

-include $(ALL_OBJS:.o=.d)
