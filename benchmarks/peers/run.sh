#!/usr/bin/env bash
# Peer benchmark: quadmppi vs pytorch-mppi and jax-mppi on the same quadrotor problem.
# Creates the venvs if missing, installs the peers, runs bench.py once (a few minutes on
# 2 cores) and writes benchmarks/peers/results.{json,md}. Arguments go to bench.py;
# `run.sh --install-only` stops after the installs.
#
#   .venv-peers      Python 3.11 (PEERS_PYTHON, default python3): quadmppi + `.[peers]`,
#                    torch pinned to 2.13.0 first (the CPU wheel this machine keeps on disk;
#                    an unpinned torch would download a multi-GB CUDA build).
#   .venv-peers-jax  Python >= 3.12 (PEERS_JAX_PYTHON, else the first python3.13/3.12 that
#                    runs, pyenv's included): quadmppi + jax + jax-mppi, which requires 3.12.
#                    jax-mppi 0.3.0 is an sdist whose CMake build compiles a CUDA extension
#                    whenever nvcc is found (and then needs Eigen3); the CPU benchmark needs
#                    none of it, so CUDA is switched off for that build.
# Neither venv is needed by `make test`.
set -uo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
cd "$ROOT" || exit 1
TV=.venv-peers
JV=.venv-peers-jax
LOG=$(mktemp -d)
INSTALL_ONLY=0
if [ "${1:-}" = "--install-only" ]; then INSTALL_ONLY=1; shift; fi

say() { printf '[peers] %s\n' "$*" >&2; }

if ! "$TV/bin/python" -c "import torch, pytorch_mppi, quadmppi" 2>/dev/null; then
    say "installing $TV (torch 2.13.0, pytorch-mppi, quadmppi)"
    "${PEERS_PYTHON:-python3}" -m venv "$TV" || exit 1
    "$TV/bin/pip" install -q --upgrade pip >"$LOG/torch.log" 2>&1
    if ! "$TV/bin/pip" install -q "torch==2.13.0" >>"$LOG/torch.log" 2>&1 \
        || ! "$TV/bin/pip" install -q -e ".[peers]" >>"$LOG/torch.log" 2>&1; then
        grep -v '^WARNING: Location' "$LOG/torch.log" | tail -20 >&2
        say "install of $TV failed"
        exit 1
    fi
fi

find_py312() {
    local c
    for c in "${PEERS_JAX_PYTHON:-}" python3.13 python3.12 python3 \
        "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.1[2-9]*/bin/python3; do
        [ -n "$c" ] || continue
        if "$c" -c 'import sys; sys.exit(sys.version_info < (3, 12))' >/dev/null 2>&1; then
            echo "$c"
            return 0
        fi
    done
    return 1
}

JAX_ARGS=()
if ! "$JV/bin/python" -c "import jax, jax_mppi, quadmppi" 2>/dev/null; then
    if PY312=$(find_py312); then
        say "installing $JV with $PY312 (jax, jax-mppi, quadmppi)"
        rm -rf "$JV"
        if "$PY312" -m venv "$JV" >"$LOG/jax.log" 2>&1 \
            && "$JV/bin/pip" install -q --upgrade pip >>"$LOG/jax.log" 2>&1 \
            && CMAKE_ARGS="-DCMAKE_DISABLE_FIND_PACKAGE_CUDAToolkit=ON" \
                "$JV/bin/pip" install -q -e . "jax>=0.12.1" "jax-mppi>=0.3.0" >>"$LOG/jax.log" 2>&1 \
            && "$JV/bin/python" -c "import jax, jax_mppi" >>"$LOG/jax.log" 2>&1; then
            :
        else
            why=$(grep -v '^WARNING: Location' "$LOG/jax.log" | grep -E 'ERROR|Error|error' | tail -1)
            say "jax-mppi did not install: $why"
            JAX_ARGS=(--jax-skip-reason "install failed: ${why:-see pip output}")
        fi
    else
        say "no Python >= 3.12 found: jax-mppi (Requires-Python >= 3.12) is left out"
        JAX_ARGS=(--jax-skip-reason "no Python >= 3.12 on this machine (jax-mppi requires it)")
    fi
fi

if [ "$INSTALL_ONLY" = 1 ]; then
    say "installed: $("$TV/bin/python" -c 'import torch, importlib.metadata as m; print("torch", torch.__version__, "pytorch-mppi", m.version("pytorch-mppi"))')"
    "$JV/bin/python" -c 'import importlib.metadata as m; print("[peers] installed: jax", m.version("jax"), "jax-mppi", m.version("jax-mppi"))' >&2 2>/dev/null || true
    exit 0
fi
exec "$TV/bin/python" benchmarks/peers/bench.py "${JAX_ARGS[@]}" "$@"
