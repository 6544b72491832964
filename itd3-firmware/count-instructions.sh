#!/bin/sh
# Instructions executed by one `act` call on the emulated Cortex-M4F, per shipped compact file:
# QEMU runs the `count` binary one instruction per translation block and logs every block it
# executes; the lines between the two calls of `itd3_mark` are the call's instructions.
# Usage (in itd3-firmware/): ./count-instructions.sh
set -eu
cargo build --release --bin count
bin=target/thumbv7em-none-eabihf/release/count
raw=$(nm "$bin" | awk '$3 == "itd3_mark" { print $1 }')
mark=$(printf '%08x' $((0x$raw & ~1)))  # nm sets the Thumb bit; the trace shows even PCs
log=$(mktemp)
qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic \
    -semihosting-config enable=on,target=native -singlestep -d exec,nochain -D "$log" -kernel "$bin"
awk -F'[][/]' -v mark="$mark" '
    /^Trace/ { n++; if ($3 == mark) { m[++k] = n } }
    END {
        if (k != 4) { print "expected 4 marker calls, saw " k; exit 1 }
        printf "itd3 compact int8: %d instructions per act\n", m[2] - m[1] - 1
        printf "itd3 compact f32:  %d instructions per act\n", m[4] - m[3] - 1
    }' "$log"
rm -f "$log"
