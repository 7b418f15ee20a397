#!/bin/bash
# The GPIO stepper in the running daemon: tofmosaicd --scan-once with
# [turntable] backend = gpio on the fake chip (test-only; no home switch
# wired, so homing takes the present position). The pulse thread turns the
# table, the simulated camera looks from where it turned, and the scan
# registers as it does on the simulated turntable.
. "$(dirname "$0")/lib.bash"; netns_reexec "$@"

make_config "$T/gpio.conf" "turntable.backend=gpio" "gpio_stepper.chip=fake:stepper" "gpio_stepper.home_line=" \
  "turntable.speed_dps=60" "turntable.accel_dps2=240"
dir=$("$DAEMON" --config "$T/gpio.conf" --scan-once 2>"$T/daemon.log") || { cat "$T/daemon.log"; fail "scan failed"; }
grep -q '"complete": true' "$dir/scan.json" || fail "scan.json not complete"
n=$(grep -c "registered by features" "$T/daemon.log" || true)
[ "$n" -ge 5 ] || { cat "$T/daemon.log"; fail "only $n of 7 pairs registered by features: the camera did not turn with the table"; }
ok "a complete scan on the GPIO stepper, $n of 7 pairs registered by features"

# a wrong line stops the daemon with one clear line
"$DAEMON" --config "$T/gpio.conf" --set gpio_stepper.step_line=GPIO77 --scan-once >/dev/null 2>"$T/bad.log" &&
  fail "the daemon started with a step line the chip lacks"
grep -q "turntable gpio: step line: GPIO line 'GPIO77' on fake-stepper \[fake:stepper\]: no line has that name" "$T/bad.log" ||
  { cat "$T/bad.log"; fail "no clear error for a missing step line"; }
ok "a missing line: $(grep -o 'turntable gpio:.*' "$T/bad.log")"

# the example config loads, and on a machine without that chip the daemon
# says which chip it looked for and what there is
"$DAEMON" --config conf/examples/pi-gpio-stepper.conf --print-config >"$T/example.txt" 2>&1 ||
  { cat "$T/example.txt"; fail "conf/examples/pi-gpio-stepper.conf does not load"; }
# the example is a real box: the SR4000, not the simulated camera
awk '/^\[camera\]/ { c = 1; next } /^\[/ { c = 0 } c && /^backend *=/ { print $3 }' "$T/example.txt" | grep -qx sr4k ||
  fail "conf/examples/pi-gpio-stepper.conf does not use the sr4k camera"
if ! ls /dev/gpiochip* >/dev/null 2>&1; then
  # (the simulated camera here, so that the turntable is what fails)
  "$DAEMON" --config conf/examples/pi-gpio-stepper.conf --set store.root="$T/ex" --set lcm.url=memq:// \
    --set camera.backend=sim --scan-once >/dev/null 2>"$T/ex.log" && fail "the Pi example started without a GPIO chip"
  grep -q "turntable gpio: GPIO chip 'pinctrl-rp1': no chip has that name or label (this machine has no GPIO chips in /dev)" "$T/ex.log" ||
    { cat "$T/ex.log"; fail "no clear error for a missing chip"; }
  ok "the Pi example on this machine: $(grep -o 'turntable gpio:.*' "$T/ex.log")"
fi
