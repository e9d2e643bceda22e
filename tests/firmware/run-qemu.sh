#!/usr/bin/env bash
# Builds every firmware binary of tests/firmware (src/main.rs = yopo-fw, src/bin/*.rs), runs each
# under QEMU mps2-an500 (Cortex-M7) with semihosting and -icount shift=0, runs the golden image
# also on a second core (mps3-an547, Cortex-M55, portable kernels), and prints the budget table.
# Fails when a binary fails (its exit code is its verdict) or a budget is exceeded.
#
#   tests/firmware/run-qemu.sh            # build + run all + budgets
#   KEEP_LOGS=dir tests/firmware/run-qemu.sh   # also keep each binary's output in dir
#
# Budgets (bytes / instructions), overridable from the environment:
set -euo pipefail
cd "$(dirname "$0")"

FLASH_BUDGET=${FLASH_BUDGET:-1048576}            # 1 MiB: code + rodata + model (+ .data image)
RAM_BUDGET=${RAM_BUDGET:-524288}                 # 512 KiB: .data + .bss (arena) + .uninit + stack high-water
INFERENCE_BUDGET=${INFERENCE_BUDGET:-86000000}   # instructions per inference, worst golden case (DSP kernel: 68.5 M)
PORTABLE_BUDGET=${PORTABLE_BUDGET:-240000000}    # the same with the portable kernels (YOPO_NO_DSP: 212 M)
# Preprocessing of a D435-like 848 x 480 16UC1 frame, nearest (the golden case of that name).
CAMERA_PREPROCESS_BUDGET=${CAMERA_PREPROCESS_BUDGET:-1000000}
CPI=${CYCLES_PER_INSTRUCTION:-1.0}               # M7 cycles per instruction for the latency estimate
CLOCK_MHZ=${CLOCK_MHZ:-480}
QEMU=${QEMU:-qemu-system-arm}

find_size() {
  if command -v llvm-size >/dev/null 2>&1; then echo llvm-size; return; fi
  local s
  s=$(ls "$(rustc --print sysroot)"/lib/rustlib/*/bin/llvm-size 2>/dev/null | head -n1 || true)
  if [ -n "$s" ]; then echo "$s"; return; fi
  echo "run-qemu.sh: no llvm-size (apt-get install llvm, or rustup component add llvm-tools)" >&2
  exit 2
}
SIZE=$(find_size)
command -v "$QEMU" >/dev/null || { echo "run-qemu.sh: $QEMU missing (apt-get install qemu-system-arm)" >&2; exit 2; }

OUT=target/thumbv7em-none-eabihf/release
# The same golden image with the portable kernels only (core/build.rs honours YOPO_NO_DSP),
# built first in the same target directory, so the dependencies are compiled once; only
# yopo-core and the firmware are rebuilt for the DSP image after it.
YOPO_NO_DSP=1 cargo build --release --bin yopo-fw --quiet
PORTABLE_ELF=target/yopo-fw-portable.elf
cp "$OUT/yopo-fw" "$PORTABLE_ELF"
# The same golden image for a second core, the Cortex-M55 of QEMU's MPS3 AN547
# (thumbv8m.main-none-eabihf, memory-an547.x), with the portable kernels: the golden plans must
# match there too, bit for bit.
M55_ELF=target/thumbv8m.main-none-eabihf/release/yopo-fw
YOPO_NO_DSP=1 cargo build --release --bin yopo-fw --target thumbv8m.main-none-eabihf --quiet
# The real-time model's layers: the kernels image again, built with its blob (build.rs reads
# YOPO_KERNELS_BLOB), before the default build below rebuilds it with compact-random.blob.
RT_ARCH=${RT_ARCH:-rt-wide}
RT_BLOB=../../weights/$RT_ARCH.blob
RT_ELF=target/kernels-$RT_ARCH.elf
YOPO_KERNELS_BLOB=$RT_BLOB cargo build --release --bin kernels --quiet
cp "$OUT/kernels" "$RT_ELF"
cargo build --release --bins --quiet
BINS=(yopo-fw)
# `coprocessor` serves a test bench (`yopo sim --planner firmware`) instead of exiting: it is
# built here and flown by the simulator's tests.
for f in src/bin/*.rs; do
  b=$(basename "$f" .rs)
  [ -e "$f" ] && [ "$b" != coprocessor ] && BINS+=("$b")
done

if [ -n "${KEEP_LOGS:-}" ]; then
  LOGDIR=$KEEP_LOGS
  mkdir -p "$LOGDIR"
else
  LOGDIR=$(mktemp -d)
  trap 'rm -rf "$LOGDIR"' EXIT
fi
fail=0
# The images run at once (each emulates on one core; -icount makes every count independent of
# the host's load), then their logs are printed in order.
start_image() { # name elf [cpu machine]
  timeout 600 "$QEMU" -cpu "${3:-cortex-m7}" -machine "${4:-mps2-an500}" -nographic \
    -semihosting-config enable=on,target=native -icount shift=0 -kernel "$2" \
    >"$LOGDIR/$1.log" 2>&1 &
  pids+=($!) names+=("$1") boards+=("-machine ${4:-mps2-an500} -cpu ${3:-cortex-m7}")
}
pids=() names=() boards=()
for b in "${BINS[@]}"; do start_image "$b" "$OUT/$b"; done
start_image "kernels-$RT_ARCH" "$RT_ELF"
start_image yopo-fw-portable "$PORTABLE_ELF"
start_image yopo-fw-m55 "$M55_ELF" cortex-m55 mps3-an547
for i in "${!pids[@]}"; do
  name=${names[$i]}
  echo "=== $name (qemu-system-arm ${boards[$i]} -icount shift=0)"
  set +e
  wait "${pids[$i]}"
  rc=$?
  set -e
  cat "$LOGDIR/$name.log"
  if [ $rc -ne 0 ]; then echo "FAIL: $name exited with $rc"; fail=1; else echo "ok: $name"; fi
done

# --- budget table of yopo-fw -------------------------------------------------------------
log="$LOGDIR/yopo-fw.log"
fw() { awk -v k="$1" '$1 == "FW" && $2 == k { print $3 }' "${2:-$log}" | tail -n1; }
sec() { "$SIZE" -A -d "$OUT/yopo-fw" | awk -v s="$1" '$1 == s { print $2 }' | head -n1; }
num() { echo "${1:-0}"; }
vt=$(num "$(sec .vector_table)"); text=$(num "$(sec .text)"); ro=$(num "$(sec .rodata)")
data=$(num "$(sec .data)"); bss=$(num "$(sec .bss)"); uninit=$(num "$(sec .uninit)")
golden=$(num "$(sec .golden)")
flash=$((vt + text + ro + data))
static=$((data + bss + uninit))
stack=$(num "$(fw stack_high_water)")
ram=$((static + stack))
infer=$(num "$(fw instructions_inference_max)")
model=$(num "$(fw model_bytes)")
arena=$(num "$(fw arena_static)")
pre=$(num "$(fw instructions_preprocess_max)"); bb=$(num "$(fw instructions_backbone_max)")
dec=$(num "$(fw instructions_decode_max)"); macs=$(num "$(fw macs)")
mean=$(num "$(fw instructions_inference_mean)")

# (runs in $(...): the caller turns OVER into the exit code, see the end)
status() { if [ "$1" -le "$2" ]; then echo ok; else echo OVER; fi; }
ms() { awk -v i="$1" -v c="$CPI" -v f="$CLOCK_MHZ" 'BEGIN { printf "%.1f", i * c / (f * 1000) }'; }
per_mac() { awk -v i="$1" -v m="$2" 'BEGIN { if (m > 0) printf "%.3f", i / m; else print "-" }'; }
# A plan every n-th frame of a 30 Hz camera, n = ceil(latency / 33.3 ms): "every n: f Hz".
replan() {
  awk -v i="$1" -v c="$CPI" -v f="$CLOCK_MHZ" 'BEGIN {
    ms = i * c / (f * 1000); n = int(ms / (1000 / 30)); if (n * 1000 / 30 < ms) n++; if (n < 1) n = 1
    printf "every %d: %.1f Hz", n, 30 / n }'
}

s_flash=$(status "$flash" "$FLASH_BUDGET")
s_ram=$(status "$ram" "$RAM_BUDGET")
s_inf=$(status "$infer" "$INFERENCE_BUDGET")
# Per-case lines: `FW preprocess_case <name> <instructions> fill <instructions>`.
case_pre() { awk -v n="$1" '$1 == "FW" && $2 == "preprocess_case" && $3 == n { print $4 }' "$log" | tail -n1; }
case_fill() { awk -v n="$1" '$1 == "FW" && $2 == "preprocess_case" && $3 == n { print $6 }' "$log" | tail -n1; }
cam_cfg() { awk -v n="$1" '$1 == "FW" && $2 == "camera_config_instructions" && $3 == n { print $4 }' "$log" | tail -n1; }
cam_near=$(num "$(case_pre d435/forest-4/848x480-nearest)")
s_cam=$(status "$cam_near" "$CAMERA_PREPROCESS_BUDGET")
[ "$cam_near" -gt 0 ] || { echo "no preprocessing count of the D435-like case"; fail=1; }
plog="$LOGDIR/yopo-fw-portable.log"
p_infer=$(num "$(fw instructions_inference_max "$plog")")
p_bb=$(num "$(fw instructions_backbone_max "$plog")")
p_stack=$(num "$(fw stack_high_water "$plog")")
s_pinf=$(status "$p_infer" "$PORTABLE_BUDGET")
[ "$p_infer" -gt 0 ] || { echo "no instruction count from yopo-fw-portable"; fail=1; }
[ "$infer" -gt 0 ] || { echo "no instruction count from yopo-fw"; fail=1; }

echo
echo "=== budgets: yopo-fw, $($QEMU --version | head -n1), mps2-an500 Cortex-M7, -icount shift=0"
printf '%-58s %14s %14s  %s\n' item measured budget status
printf '%-58s %14d %14d  %s\n' "flash: .vector_table+.text+.rodata+.data (bytes)" "$flash" "$FLASH_BUDGET" "$s_flash"
printf '%-58s %14d\n' "  of which model blob (bytes)" "$model"
printf '%-58s %14d\n' "  golden test inputs, .golden, outside the budget (bytes)" "$golden"
printf '%-58s %14d\n' "RAM static: .data+.bss+.uninit (bytes)" "$static"
printf '%-58s %14d\n' "  of which planner arena (bytes)" "$arena"
printf '%-58s %14d\n' "RAM stack high-water, painted stack (bytes)" "$stack"
printf '%-58s %14s\n' "  of which Planner::plan (stack repainted before) (bytes)" "$(fw stack_plan_high_water)"
printf '%-58s %14s\n' "  camera configuration, Planner::with_camera (bytes)" "$(fw stack_camera_config_high_water)"
printf '%-58s %14d %14d  %s\n' "RAM total (bytes)" "$ram" "$RAM_BUDGET" "$s_ram"
printf '%-58s %14d %14d  %s\n' "instructions per inference, worst case" "$infer" "$INFERENCE_BUDGET" "$s_inf"
printf '%-58s %14d\n' "  preprocess (worst case)" "$pre"
printf '%-58s %14d\n' "  backbone: observation + network (worst case)" "$bb"
printf '%-58s %14d\n' "  decode + MINCO + select (worst case)" "$dec"
printf '%-58s %14d\n' "instructions per inference, mean over cases" "$mean"
printf '%-58s %14s\n' "backbone instructions per MAC ($macs MACs)" "$(per_mac "$bb" "$macs")"
printf '%-58s %14s\n' "est. latency @${CLOCK_MHZ} MHz, ${CPI} cycles/instruction (ms)" "$(ms "$infer")"
printf '%-58s %14s\n' "  replanning with a 30 Hz depth camera" "$(replan "$infer")"
printf '%-58s %14s\n' "dead-end recovery per plan (steer + update), worst case" "$(fw recovery_instructions_max)"
printf '%-58s %14s\n' "  recovery state, Recovery (bytes, in the caller's RAM)" "$(fw recovery_bytes)"
printf '%-58s %14s\n' "model load (CRC + validation, once at boot), instructions" "$(fw model_load_instructions)"
printf '%-58s %14s\n' "boot self-test (one known-answer inference), instructions" "$(fw self_test_instructions)"
echo "cameras (golden cases with a camera; not in the worst case above):"
printf '%-58s %14d %14d  %s\n' "  preprocess, D435-like 848x480 16UC1, nearest" "$cam_near" "$CAMERA_PREPROCESS_BUDGET" "$s_cam"
printf '%-58s %14s\n' "    of which hole filling" "$(case_fill d435/forest-4/848x480-nearest)"
printf '%-58s %14s\n' "  preprocess, the same frame, min depth" "$(case_pre d435/forest-4/848x480-min-depth)"
printf '%-58s %14s\n' "  preprocess, 424x240 0.25 mm, pitched 10 deg (52 % out of view)" "$(case_pre l515-like/columns-5/424x240-pitch-10deg)"
printf '%-58s %14s\n' "  camera configuration (tables, once), D435-like" "$(cam_cfg d435/forest-4/848x480-nearest)"
printf '%-58s %14s\n' "  camera configuration (tables, once), pitched" "$(cam_cfg l515-like/columns-5/424x240-pitch-10deg)"
echo "portable kernels (YOPO_NO_DSP=1, same golden cases, verdict $(fw verdict "$plog")):"
printf '%-58s %14d %14d  %s\n' "  instructions per inference, worst case" "$p_infer" "$PORTABLE_BUDGET" "$s_pinf"
printf '%-58s %14s\n' "  backbone instructions per MAC" "$(per_mac "$p_bb" "$macs")"
printf '%-58s %14s\n' "  est. latency @${CLOCK_MHZ} MHz, ${CPI} cycles/instruction (ms)" "$(ms "$p_infer")"
printf '%-58s %14d\n' "  stack high-water (bytes)" "$p_stack"
mlog="$LOGDIR/yopo-fw-m55.log"
m_infer=$(num "$(fw instructions_inference_max "$mlog")")
m_bb=$(num "$(fw instructions_backbone_max "$mlog")")
[ "$m_infer" -gt 0 ] || { echo "no instruction count from yopo-fw-m55"; fail=1; }
echo "second core: Cortex-M55 (mps3-an547, thumbv8m.main-none-eabihf), portable kernels, same golden cases, verdict $(fw verdict "$mlog"):"
printf '%-58s %14d\n' "  instructions per inference, worst case" "$m_infer"
printf '%-58s %14s\n' "  backbone instructions per MAC" "$(per_mac "$m_bb" "$macs")"
printf '%-58s %14s\n' "  decode + MINCO + select (worst case)" "$(fw instructions_decode_max "$mlog")"
# Per layer: the `FW-layer` lines of both golden images (one inference each, in op order).
layers() { awk '$1 == "FW-layer" && $2 == "op" { print $3, $4, $5, $7, $9, $11 }' "$1"; }
echo "per layer (instructions, and per MAC), DSP image | portable image:"
paste -d' ' <(layers "$log") <(layers "$plog" | awk '{ print $6 }') | awk '{
  d = ($5 > 0) ? sprintf("%.2f", $6 / $5) : "-"; p = ($5 > 0) ? sprintf("%.2f", $7 / $5) : "-"
  printf "  op %2d %-4s %-6s -> %-10s %9d MACs %11d (%5s) | %11d (%5s)\n", $1, $2, $3, $4, $5, $6, d, $7, p }'
# The real-time model: its network measured by the kernels image built with its blob (the
# kernels are data-independent), preprocessing and decode by the golden image (they do not
# depend on the model). Flash and RAM: yopo-fw's, with this blob and this arena in place of the
# golden image's (derived, not a separate image). The targets are the real-time budgets; they
# are printed and enforced: a model or kernel change that breaks one fails the run
# (RT_BUDGETS=report only prints them, for experiments).
rlog="$LOGDIR/kernels-$RT_ARCH.log"
rt_net=$(num "$(fw kernels_inference_instructions "$rlog")")
rt_macs=$(num "$(fw kernels_inference_macs "$rlog")")
rt_model=$(num "$(fw kernels_model_bytes "$rlog")")
rt_arena=$(( $(num "$(fw kernels_model_arena_bytes "$rlog")") + 96 * 160 ))
rt_plan=$((rt_net + dec))
rt_infer=$((pre + rt_net + dec))
rt_flash=$((flash - model + rt_model))
rt_ram=$((ram - arena + rt_arena))
[ "$rt_net" -gt 0 ] || { echo "no instruction count from kernels-$RT_ARCH"; fail=1; }
RT_PLAN_BUDGET=${RT_PLAN_BUDGET:-14000000}
RT_PER_MAC_BUDGET=${RT_PER_MAC_BUDGET:-1.15}
RT_RAM_BUDGET=${RT_RAM_BUDGET:-262144}
RT_FLASH_BUDGET=${RT_FLASH_BUDGET:-524288}
rt_per_mac=$(per_mac "$rt_net" "$rt_macs")
s_rt_plan=$(status "$rt_plan" "$RT_PLAN_BUDGET")
s_rt_mac=$(awk -v a="$rt_per_mac" -v b="$RT_PER_MAC_BUDGET" 'BEGIN { print (a <= b) ? "ok" : "OVER" }')
s_rt_ram=$(status "$rt_ram" "$RT_RAM_BUDGET")
s_rt_flash=$(status "$rt_flash" "$RT_FLASH_BUDGET")
rt_verdict=$(sed -n 's/^kernels: //p' "$rlog" | tail -n1)
echo "real-time model $RT_ARCH (network: image kernels-$RT_ARCH, verdict ${rt_verdict:-none}; preprocess, decode: yopo-fw):"
printf '%-58s %14d %14d  %s\n' "  network + decode + MINCO + select, worst case" "$rt_plan" "$RT_PLAN_BUDGET" "$s_rt_plan"
printf '%-58s %14s %14s  %s\n' "  network instructions per MAC ($rt_macs MACs)" "$rt_per_mac" "$RT_PER_MAC_BUDGET" "$s_rt_mac"
printf '%-58s %14d %14d  %s\n' "  RAM total (bytes; yopo-fw with this arena, derived)" "$rt_ram" "$RT_RAM_BUDGET" "$s_rt_ram"
printf '%-58s %14d %14d  %s\n' "  flash (bytes; yopo-fw with this blob, derived)" "$rt_flash" "$RT_FLASH_BUDGET" "$s_rt_flash"
printf '%-58s %14d\n' "    of which model blob (bytes)" "$rt_model"
printf '%-58s %14d\n' "  planner arena: depth image + activations (bytes)" "$rt_arena"
printf '%-58s %14d\n' "  instructions per plan with preprocessing" "$rt_infer"
printf '%-58s %14s\n' "  est. latency @${CLOCK_MHZ} MHz, ${CPI} cycles/instruction (ms)" "$(ms "$rt_infer")"
printf '%-58s %14s\n' "    replanning with a 30 Hz depth camera" "$(replan "$rt_infer")"
echo "  per layer (DSP kernels, random activations):"
grep -E '^op ' "$rlog" | awk '{ printf "    %s\n", $0 }'
if [ "${RT_BUDGETS:-enforce}" != report ]; then
  for s in "$s_rt_plan" "$s_rt_mac" "$s_rt_ram" "$s_rt_flash"; do
    [ "$s" = ok ] || { echo "FAIL: the real-time model is over a budget"; fail=1; break; }
  done
fi
extra=$(for f in "$LOGDIR"/*.log; do case "$f" in */yopo-fw.log|*/yopo-fw-portable.log|*/yopo-fw-m55.log|*/kernels-"$RT_ARCH".log) ;; *) grep -h '^FW ' "$f" || true ;; esac; done)
if [ -n "$extra" ]; then echo "other binaries:"; echo "$extra" | sed 's/^FW /  /'; fi
# The MAVLink image holds nothing of the planner: its whole flash is the endpoint, rust-mavlink's
# codecs, SHA-256, the test's frame builders, semihosting and the runtime (an upper bound of
# what the endpoint adds to a firmware).
secof() { "$SIZE" -A -d "$OUT/$1" | awk -v s="$2" '$1 == s { print $2 }' | head -n1; }
if [ -f "$OUT/mavlink" ]; then
  m_flash=$(( $(num "$(secof mavlink .vector_table)") + $(num "$(secof mavlink .text)") + $(num "$(secof mavlink .rodata)") + $(num "$(secof mavlink .data)") ))
  m_static=$(( $(num "$(secof mavlink .data)") + $(num "$(secof mavlink .bss)") + $(num "$(secof mavlink .uninit)") ))
  echo "MAVLink endpoint (image \`mavlink\`, verdict $(fw verdict "$LOGDIR/mavlink.log")):"
  printf '%-58s %14d\n' "  image flash, upper bound of the endpoint's (bytes)" "$m_flash"
  printf '%-58s %14d\n' "  image static RAM (bytes)" "$m_static"
  printf '%-58s %14s\n' "    of which MavlinkEndpoint (bytes)" "$(fw mavlink_endpoint_bytes "$LOGDIR/mavlink.log")"
  printf '%-58s %14s\n' "  stack high-water (bytes)" "$(fw mavlink_stack_high_water "$LOGDIR/mavlink.log")"
fi
# --- the firmware budget the simulator's m7-480 timing flies ----------------------------------
# `yopo sim --timing m7-480` reads weights/timing/<arch>.json; it must be what this image measured
# (the golden image runs the compact architecture). UPDATE_TIMING=1 rewrites it. The comparison
# allows max(2 SysTick ticks = 80 instructions, 0.1 %) per figure: spans are measured in whole
# ticks, so moving the code by a few bytes (another checkout path in the panic locations, another
# rustc) shifts a span by one tick without changing what the simulator flies.
# Writes (UPDATE_TIMING=1) or checks one budget file: check_timing <file> <json> <pre> <bb> <dec> <max> <mean>
check_timing() {
  local timing_file=$1 timing_json=$2 pre=$3 bb=$4 dec=$5 infer=$6 mean=$7
  recorded() { sed -n "s/^ *\"$1\": *\([0-9]*\),\{0,1\}$/\1/p" "$timing_file"; }
  if [ -n "${UPDATE_TIMING:-}" ]; then
    mkdir -p "$(dirname "$timing_file")"
    echo "$timing_json" >"$timing_file"
    echo "wrote $timing_file"
    return
  elif [ ! -f "$timing_file" ]; then
    echo "FAIL: $timing_file missing (UPDATE_TIMING=1 tests/firmware/run-qemu.sh writes it)"
    fail=1
    return
  fi
  local timing_ok=1 pair key now was delta allowed
  for pair in "preprocess:$pre" "backbone:$bb" "decode:$dec" "inference_max:$infer" "inference_mean:$mean"; do
    key=${pair%%:*}
    now=${pair#*:}
    was=$(recorded "$key")
    if [ -z "$was" ]; then
      echo "FAIL: $timing_file has no \"$key\""
      timing_ok=0
      continue
    fi
    delta=$((now > was ? now - was : was - now))
    allowed=$((was / 1000 > 80 ? was / 1000 : 80))
    if [ "$delta" -gt "$allowed" ]; then
      echo "FAIL: $key measured $now, $timing_file says $was (off by $delta, more than $allowed)"
      timing_ok=0
    elif [ "$delta" -ne 0 ]; then
      echo "note: $key measured $now, $timing_file says $was (off by $delta, within $allowed)"
    fi
  done
  if [ "$timing_ok" = 1 ]; then
    echo "timing budget $timing_file matches this measurement"
  else
    echo "(UPDATE_TIMING=1 tests/firmware/run-qemu.sh rewrites it)"
    fail=1
  fi
}
check_timing ../../weights/timing/compact.json "$(printf '{\n  "arch": "compact",\n  "measured_on": "QEMU mps2-an500 Cortex-M7, -icount shift=0, Arm DSP kernels, worst of %s golden cases",\n  "preprocess": %d,\n  "backbone": %d,\n  "decode": %d,\n  "inference_max": %d,\n  "inference_mean": %d\n}' \
  "$(fw cases)" "$pre" "$bb" "$dec" "$infer" "$mean")" "$pre" "$bb" "$dec" "$infer" "$mean"
# The real-time model: its network from kernels-$RT_ARCH (data-independent, so every golden case
# has the same), preprocessing and decode from the golden image.
rt_mean=$((mean - bb + rt_net))
check_timing "../../weights/timing/$RT_ARCH.json" "$(printf '{\n  "arch": "%s",\n  "measured_on": "QEMU mps2-an500 Cortex-M7, -icount shift=0, Arm DSP kernels; network: the kernels image with this blob, preprocess and decode: worst of %s golden cases",\n  "preprocess": %d,\n  "backbone": %d,\n  "decode": %d,\n  "inference_max": %d,\n  "inference_mean": %d\n}' \
  "$RT_ARCH" "$(fw cases)" "$pre" "$rt_net" "$dec" "$rt_infer" "$rt_mean")" "$pre" "$rt_net" "$dec" "$rt_infer" "$rt_mean"
for s in "$s_flash" "$s_ram" "$s_inf" "$s_pinf" "$s_cam"; do
  [ "$s" = ok ] || { echo "FAIL: over budget"; fail=1; break; }
done
[ "$(fw verdict)" = PASS ] && [ "$(fw verdict "$plog")" = PASS ] && [ "$(fw verdict "$mlog")" = PASS ] || fail=1
exit $fail
