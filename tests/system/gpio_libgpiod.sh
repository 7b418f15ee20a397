#!/bin/bash
# The GPIO seam over each libgpiod API, as far as a machine without GPIO
# chips allows: the build's own implementation (libgpiod 1.6 on Debian 12)
# and, compiled here, the libgpiod 2.x one against libgpiod's C sources
# that the PyPI sdist of `gpiod` bundles (built statically into
# BUILD/gpiod2). Missing chips and lines give errors that name them. When
# pip cannot reach PyPI only the 2.x part is skipped, and it says so.
. "$(dirname "$0")/lib.bash"

GPIOD_PY_VERSION=2.2.0   # bundles libgpiod 2.1.2
probe=$TOOLS/gpio_probe

check_errors() { # PROBE IMPLEMENTATION-WORDS
  local p=$1 want=$2 out
  out=$("$p") || fail "$p: no output"
  [[ $out == *"$want"* ]] || fail "$p says '$out', expected $want"
  out=$("$p" /dev/gpiochip-none) && fail "$p opened a missing chip"
  [[ $out == *"/dev/gpiochip-none"*"does not exist"* ]] || fail "missing path: $out"
  out=$("$p" no-such-label) && fail "$p opened a missing label"
  [[ $out == *"'no-such-label': no chip has that name or label"* ]] || fail "missing label: $out"
  out=$("$p" 77) && fail "$p opened chip 77"
  [[ $out == *"/dev/gpiochip77 does not exist"* ]] || fail "missing number: $out"
  out=$("$p" /dev/null) && fail "$p took /dev/null for a chip"
  [[ $out == *"/dev/null"* ]] || fail "/dev/null: $out"
  out=$("$p" fake:probe GPIO5 31 GPIO40 32) && fail "$p found lines a fake chip lacks"
  [[ $out == *"line GPIO5 (offset 5): 0"* && $out == *"line 31 (offset 31): 0"* ]] || fail "fake lines: $out"
  [[ $out == *"'GPIO40' on fake-probe [fake:probe]: no line has that name"* ]] || fail "missing line name: $out"
  [[ $out == *"line 32 on fake-probe [fake:probe]: the chip has only 32 lines"* ]] || fail "line offset: $out"
  ok "$want: missing chips and lines named in the errors"
}

check_errors "$probe" "libgpiod 1.6 (v1 API)"
# a chip the user may not open: the error says what to do
if [ "$(id -u)" = 0 ] && command -v runuser >/dev/null; then
  touch "$T/gpiochip-locked"; chmod 600 "$T/gpiochip-locked"; chmod 755 "$T"
  out=$(runuser -u nobody -- "$probe" "$T/gpiochip-locked") && fail "nobody opened a locked chip"
  [[ $out == *"gpiochip-locked: permission denied; add the user to the 'gpio' group"* ]] || fail "permission: $out"
  ok "a chip without permission: $out"
fi
# on a machine that has chips, each opens by name, by number and by label
for dev in /dev/gpiochip*; do
  [ -e "$dev" ] || break
  out=$("$probe" "$dev") || { echo "note: $out"; continue; }
  label=$(sed -n 's/^chip: .* label \(.*\), .*/\1/p' <<<"$out")
  "$probe" "$label" >/dev/null || fail "chip $dev not found by its label $label"
  ok "$dev opens by label $label"
done

g=$BUILD_ABS/gpiod2
mkdir -p "$g"
if [ ! -f "$g/libgpiod.a" ]; then
  # pip from a venv of its own: a fresh Debian 12 has python3-venv (install-deps) but no pip
  [ -x "$g/venv/bin/pip" ] || python3 -m venv "$g/venv" >"$g/venv.log" 2>&1 ||
    { cat "$g/venv.log"; fail "python3 -m venv failed"; }
  if ! "$g/venv/bin/pip" download --no-binary :all: --no-deps -q -d "$g" "gpiod==$GPIOD_PY_VERSION" >"$g/pip.log" 2>&1; then
    tail -n 3 "$g/pip.log"
    echo "SKIP: libgpiod 2.x check: pip cannot download gpiod==$GPIOD_PY_VERSION from PyPI (above)"
    exit 77
  fi
  rm -rf "$g/src" && mkdir -p "$g/src" "$g/obj"
  tar -xzf "$g/gpiod-$GPIOD_PY_VERSION.tar.gz" -C "$g/src" --strip-components=1
  libver=$(cat "$g/src/libgpiod-version.txt")
  for f in "$g"/src/lib/*.c; do
    gcc -O2 -D_GNU_SOURCE -DGPIOD_VERSION_STR="\"$libver\"" -I"$g/src/include" -I"$g/src/lib" \
        -c "$f" -o "$g/obj/$(basename "${f%.c}").o" || fail "libgpiod $libver: $f does not compile"
  done
  ar rcs "$g/libgpiod.a.tmp" "$g"/obj/*.o && mv "$g/libgpiod.a.tmp" "$g/libgpiod.a"
  echo "built libgpiod $libver from the gpiod $GPIOD_PY_VERSION sdist"
fi
# our seam with TM_LIBGPIOD_API=2, warnings as errors, linked statically
gcc -std=c11 -O2 -Wall -Wextra -Wshadow -Wstrict-prototypes -Wmissing-prototypes -Wno-unused-parameter -Werror \
    -D_GNU_SOURCE -DTM_LIBGPIOD_API=2 -Iinclude -Isrc -I"$g/src/include" \
    src/common/gpio.c src/common/gpio_fake.c src/common/gpio_gpiod1.c src/common/gpio_gpiod2.c \
    tests/tools/gpio_probe.c "$g/libgpiod.a" -lpthread -o "$g/gpio_probe2" || fail "the v2 path does not build"
ok "the libgpiod 2.x path compiles and links against libgpiod $(cat "$g/src/libgpiod-version.txt")"
check_errors "$g/gpio_probe2" "libgpiod 2.x (request API)"
