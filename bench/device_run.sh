#!/bin/sh
# The device-machine runs for the seed kernels' speed (PoCL against the naive kernels and
# numpy, then the same tests and bench on NVIDIA's OpenCL), in one call.
# Run from the checkout root on the GPU machine (16-core Skylake-AVX512 host + NVIDIA GPU),
# with the cp312 wheels of pyopencl, pytools, platformdirs, siphash24, embreex, trimesh,
# pydantic, pydantic-core, annotated-types, typing-inspection, typing_extensions and
# pocl-binary-distribution in .whl/ (see DEVELOPERS.md). BEFORE may name a checkout of the
# kernels to compare with (e.g. `git worktree add /tmp/before 935be50`).
#   sh bench/device_run.sh 2>&1 | tee $OUT/device_run.log
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl || exit 3
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
if ! python3 -c "import pyopencl as cl, sys; sys.exit(not any('NVIDIA' in p.name for p in cl.get_platforms()))"; then
    mkdir -p /etc/OpenCL/vendors
    ldconfig -p | awk '/libnvidia-opencl.so.1 /{print $NF; exit}' > /etc/OpenCL/vendors/nvidia.icd
fi
lscpu | grep -E "Model name|^CPU\(s\)"
echo "gather_data_sampling: $(cat /sys/devices/system/cpu/vulnerabilities/gather_data_sampling)"
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader

# (a) PoCL on 2 threads of the Skylake host: kernels, naive yardsticks, numpy
export POCL_MAX_PTHREAD_COUNT=2
taskset -c 0,1 python3 bench/bench_seed.py --devices cpu --scene demo --runs 10 --ref-runs 2
if [ -n "$BEFORE" ]; then
    PYTHONPATH=/tmp/site:$BEFORE taskset -c 0,1 python3 bench/bench_seed.py --devices cpu \
        --scene demo --runs 10 --no-reference
fi
unset POCL_MAX_PTHREAD_COUNT

# (b) the seed kernels' tests on NVIDIA's OpenCL, and the GPU bench at 1080p
CLAO_TEST_DEVICES=gpu python3 -m pytest -q -p no:cacheprovider tests/test_ssao.py \
    tests/test_bilateral.py tests/test_blinn_phong.py tests/test_hard_cases.py \
    tests/test_portable_speed.py tests/test_constants.py
python3 bench/bench_seed.py --devices gpu --scene demo --size 1920x1080 --runs 20 --no-reference
