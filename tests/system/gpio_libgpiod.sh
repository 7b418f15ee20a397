#!/bin/bash
# The GPIO seam over each libgpiod API, as far as a machine without GPIO
# chips allows: the build's own implementation (libgpiod 1.6 on Debian 12)
# and, compiled here, the libgpiod 2.x one against libgpiod's C sources as
# Debian 13 ships them (built statically into BUILD/gpiod2). Missing chips
# and lines give errors that name them. When Debian's archive cannot be
# reached only the 2.x part is skipped, and it says so.
. "$(dirname "$0")/lib.bash"

GPIOD2_ARCHIVE=http://deb.debian.org/debian
GPIOD2_SUITE=trixie     # Debian 13: libgpiod 2.2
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
  # Debian 13 (trixie) ships libgpiod 2: apt reads the signed source index
  # into a state directory of its own (the system's sources and lists are
  # untouched) and names the upstream tarball and its SHA256; the tarball is
  # kept only if it has that hash. Debian's archive is what every Debian 12
  # box reaches; PyPI over TLS may not be (a fresh root lacks the CA that a
  # proxy between it and PyPI signs with).
  a=$g/apt
  rm -rf "$a" && mkdir -p "$a/lists/partial" "$a/cache/archives/partial"
  echo "deb-src $GPIOD2_ARCHIVE $GPIOD2_SUITE main" >"$a/sources.list"
  apt_opts=(-o Dir::Etc::SourceList="$a/sources.list" -o Dir::Etc::SourceParts=/nonexistent
            -o Dir::State::Lists="$a/lists" -o Dir::Cache="$a/cache"
            -o APT::Sandbox::User=root -o Debug::NoLocking=1)
  if ! apt-get -q "${apt_opts[@]}" update >"$a/update.log" 2>&1; then
    tail -n 3 "$a/update.log"
    echo "SKIP: libgpiod 2.x check: apt cannot read $GPIOD2_SUITE's source index from $GPIOD2_ARCHIVE (above)"
    exit 77
  fi
  uri=$(cd "$a" && apt-get "${apt_opts[@]}" --print-uris source libgpiod 2>/dev/null | grep '\.orig\.tar\.')
  read -r url name _ sum <<<"$uri"
  url=${url//\'/}; sum=${sum#SHA256:}
  [[ $name == libgpiod_2.*.orig.tar.* && ${#sum} == 64 ]] ||
    fail "$GPIOD2_SUITE's index names no libgpiod 2 tarball with a SHA256: '$uri'"
  python3 -c '
import hashlib, sys, urllib.request
url, path, want = sys.argv[1:]
data = urllib.request.urlopen(url, timeout=120).read()
got = hashlib.sha256(data).hexdigest()
if got != want:
    sys.exit(f"{url}: SHA256 {got}, the signed index says {want}")
open(path, "wb").write(data)' "$url" "$g/$name" "$sum" || fail "libgpiod 2 source from $url"
  libver=${name#libgpiod_}; libver=${libver%.orig.tar.*}
  rm -rf "$g/src" && mkdir -p "$g/src" "$g/obj"
  tar -xf "$g/$name" -C "$g/src" --strip-components=1 || fail "cannot unpack $name"
  echo "$libver" >"$g/src/libgpiod-version.txt"
  for f in "$g"/src/lib/*.c; do
    gcc -O2 -D_GNU_SOURCE -DGPIOD_VERSION_STR="\"$libver\"" -I"$g/src/include" -I"$g/src/lib" \
        -c "$f" -o "$g/obj/$(basename "${f%.c}").o" || fail "libgpiod $libver: $f does not compile"
  done
  ar rcs "$g/libgpiod.a.tmp" "$g"/obj/*.o && mv "$g/libgpiod.a.tmp" "$g/libgpiod.a"
  echo "built libgpiod $libver from Debian $GPIOD2_SUITE's source ($name, its SHA256 as the index signs it)"
fi
# our seam with TM_LIBGPIOD_API=2, warnings as errors, linked statically
gcc -std=c11 -O2 -Wall -Wextra -Wshadow -Wstrict-prototypes -Wmissing-prototypes -Wno-unused-parameter -Werror \
    -D_GNU_SOURCE -DTM_LIBGPIOD_API=2 -Iinclude -Isrc -I"$g/src/include" \
    src/common/clock.c src/common/gpio.c src/common/gpio_spec.c src/common/gpio_fake.c src/common/gpio_gpiod1.c src/common/gpio_gpiod2.c \
    tests/tools/gpio_probe.c "$g/libgpiod.a" -lpthread -o "$g/gpio_probe2" || fail "the v2 path does not build"
ok "the libgpiod 2.x path compiles and links against libgpiod $(cat "$g/src/libgpiod-version.txt")"
check_errors "$g/gpio_probe2" "libgpiod 2.x (request API)"
