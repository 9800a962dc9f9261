#!/bin/sh
# The bound table of issue 18's targets in one call: `clao bench` of the seed pipeline,
# GTAO at 3 x 3 (XeGTAO's high, the target's setting), HBAO and VBAO at 2 x 2, SAO and ao.ssrt at their packaged defaults,
# the ray-traced reference at 16 spp: each stage's median (>= 30 runs after a warm-up,
# profiling events) beside its work per pixel and its bound max(bytes / bandwidth,
# taps / gather rate, flops / FMA rate) on the device, the term that sets it and the
# fraction reached.
# The device's peaks are measured once (clao/core/work.py) and printed above its table.
#
#   DEVICES=gpu SIZE=1920x1080 RUNS=30 sh bench/bench_limits.sh          # on the GPU
#   DEVICES=cpu SIZE=640x360 RUNS=10 sh bench/bench_limits.sh            # the best CPU runtime
#   DEVICES=all SIZE=640x360 RUNS=10 sh bench/bench_limits.sh            # every device
#
# Writes $OUT/limits/bench.json (OUT defaults to ./out) and prints the table. HBAO's 2 x 2
# is 2 directions x 2 steps (HBAO's directions are one-sided: 4 taps a pixel, as VBAO's
# 2 slices x 2 steps have 8); set HBAO_DIRECTIONS=4 for the same taps as VBAO.
# SCENE defaults to demo; give a scene file (e.g. a shared Sponza scene) to time that.
PY=${PYTHON:-python3}
OUT=${OUT:-out}
$PY -m clao bench "${SCENE:-demo}" --graph ssao --graph gtao --graph hbao --graph vbao \
    --graph sao --graph ssrt --graph rtao --size "${SIZE:-1920x1080}" --runs "${RUNS:-30}" \
    --devices "${DEVICES:-gpu}" \
    --set gtao.slices=3 --set gtao.steps=3 \
    --set hbao.directions="${HBAO_DIRECTIONS:-2}" --set hbao.steps=2 \
    --set vbao.slices=2 --set vbao.steps=2 \
    --set rtao.samples="${RTAO_SAMPLES:-16}" \
    --out "$OUT/limits"
