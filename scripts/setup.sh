#!/usr/bin/env bash
# Set up the pdem development environment in .venv (idempotent).
#
#   1. As root on Debian/Ubuntu, install OpenMPI and the OpenMPI build of
#      HDF5 with apt-get when they are missing.
#   2. Create .venv (python3.11 if available, else python3) and upgrade
#      pip, setuptools and wheel.
#   3. Install an MPI-enabled h5py built against the system's parallel HDF5,
#      built once and cached as a wheel outside the repository; without a
#      parallel HDF5, fall back to the serial h5py wheel from PyPI.
#   4. pip install -e '.[test]'.
#
# Environment:
#   PDEM_VENV                venv location (default: <repo>/.venv)
#   PDEM_WHEEL_CACHE         wheel cache (default: ~/.cache/pdem/wheels)
#   PDEM_PYTHON              interpreter used to create the venv
#   PDEM_SKIP_APT=1          never call apt-get
#   PDEM_SERIAL_H5PY=1       do not build the MPI h5py, use the PyPI wheel
#   PDEM_H5PY_SPEC           what to build, e.g. 'h5py==3.16.0' (default: h5py)
#   PDEM_SETUP_SKIP_PROJECT=1  stop before installing pdem itself
#   PDEM_EXTRAS              extras for the editable install (default: test)
set -euo pipefail

cd "$(dirname "$0")/.."
REPO=$PWD
VENV=${PDEM_VENV:-$REPO/.venv}
WHEEL_CACHE=${PDEM_WHEEL_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/pdem/wheels}
EXTRAS=${PDEM_EXTRAS-test}
APT_PACKAGES=(openmpi-bin libopenmpi-dev libhdf5-openmpi-dev pkg-config)
HDF5_PC=hdf5-openmpi

log() { printf '[setup] %s\n' "$*"; }
have() { command -v "$1" >/dev/null 2>&1; }

have_parallel_hdf5() {
    have mpicc && have pkg-config && pkg-config --exists "$HDF5_PC"
}

# --- 1. system packages -----------------------------------------------------
if ! have mpicc || ! have mpirun || ! have_parallel_hdf5; then
    if [ "${PDEM_SKIP_APT:-0}" != 1 ] && [ "$(id -u)" = 0 ] && have apt-get; then
        log "installing ${APT_PACKAGES[*]} with apt-get"
        export DEBIAN_FRONTEND=noninteractive
        if apt-get update -q && apt-get install -y -q --no-install-recommends "${APT_PACKAGES[@]}"; then
            hash -r
        else
            log "warning: apt-get failed; continuing without the system MPI/HDF5 packages"
        fi
    fi
fi

# --- 2. virtual environment -------------------------------------------------
pick_python() {
    local c
    for c in ${PDEM_PYTHON:-} python3.11 python3; do
        if have "$c" && "$c" -c 'import sys, venv; sys.exit(sys.version_info < (3, 10))' 2>/dev/null; then
            echo "$c"
            return 0
        fi
    done
    return 1
}

if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c 'import sys' 2>/dev/null; then
    log "reusing $VENV ($("$VENV/bin/python" -V 2>&1))"
else
    PY=$(pick_python) || { log "error: need Python >= 3.10 (python3.11 or python3) with venv"; exit 1; }
    log "creating $VENV with $PY ($("$PY" -V 2>&1))"
    rm -rf "$VENV"
    "$PY" -m venv "$VENV"
fi
VPY="$VENV/bin/python"
PIP=("$VPY" -m pip --disable-pip-version-check)

# h5py's sdist needs a newer setuptools than the one a fresh venv ships.
"${PIP[@]}" install -q --upgrade pip setuptools wheel

# --- 3. h5py ----------------------------------------------------------------
h5py_mpi() {
    "$VPY" -c 'import h5py, sys; sys.exit(0 if h5py.get_config().mpi else 1)' 2>/dev/null
}

if [ "${PDEM_SERIAL_H5PY:-0}" != 1 ] && have_parallel_hdf5; then
    if h5py_mpi; then
        log "h5py with MPI already installed ($("$VPY" -c 'import h5py; print(h5py.__version__)'))"
    else
        mpi_tag=$( (mpirun --version 2>/dev/null || true) | head -n1 | sed 's/[^0-9.]//g')
        wheel_dir="$WHEEL_CACHE/h5py-mpi-hdf5-$(pkg-config --modversion "$HDF5_PC")-openmpi-${mpi_tag:-unknown}"
        mkdir -p "$wheel_dir"
        # Run-time dependencies of an MPI h5py; the wheel then installs without an index.
        "${PIP[@]}" install -q numpy 'mpi4py>=4.0'
        if "${PIP[@]}" install -q --no-index --find-links "$wheel_dir" --force-reinstall --no-deps h5py 2>/dev/null && h5py_mpi; then
            log "h5py with MPI installed from cached wheel in $wheel_dir"
        else
            log "building h5py against $HDF5_PC with mpicc (a few minutes; cached in $wheel_dir)"
            build_tmp=$(mktemp -d)
            trap 'rm -rf "$build_tmp"' EXIT
            # Build in a throwaway venv without build isolation: h5py's isolated
            # build pins mpi4py==4.0.0, which has no wheel and takes very long
            # (and over 20 GB of memory) to compile; the mpi4py wheel from PyPI
            # serves as well for building against.
            "$VPY" -m venv "$build_tmp/venv"
            BPIP=("$build_tmp/venv/bin/python" -m pip --disable-pip-version-check)
            "${BPIP[@]}" install -q --upgrade pip 'setuptools>=77.0.1' wheel
            "${BPIP[@]}" install -q --only-binary=:all: 'Cython>=3.0,<4' 'numpy>=1.25,<3' \
                'packaging>=23' 'pkgconfig>=1.5.5' 'mpi4py>=4.0'
            # HDF5_DIR must be unset: together with HDF5_PKGCONFIG_NAME the build refuses.
            env -u HDF5_DIR CC=mpicc HDF5_MPI=ON HDF5_PKGCONFIG_NAME="$HDF5_PC" \
                "${BPIP[@]}" wheel -q --no-cache-dir --no-build-isolation --no-binary=h5py --no-deps \
                -w "$build_tmp/dist" "${PDEM_H5PY_SPEC:-h5py}"
            mv "$build_tmp"/dist/h5py-*.whl "$wheel_dir"/
            rm -rf "$build_tmp"
            "${PIP[@]}" install -q --no-index --find-links "$wheel_dir" --force-reinstall --no-deps h5py
            if ! h5py_mpi; then
                log "error: the h5py built in $wheel_dir does not report MPI support"
                exit 1
            fi
            log "h5py with MPI built and installed"
        fi
    fi
else
    if [ "${PDEM_SERIAL_H5PY:-0}" = 1 ]; then
        log "h5py: PDEM_SERIAL_H5PY=1, using the serial h5py wheel (rank 0 writes the results)"
    else
        log "h5py: no parallel HDF5 found (mpicc + pkg-config $HDF5_PC), using the serial h5py wheel (rank 0 writes the results)"
    fi
fi

# --- 4. the project ---------------------------------------------------------
if [ "${PDEM_SETUP_SKIP_PROJECT:-0}" = 1 ]; then
    log "PDEM_SETUP_SKIP_PROJECT=1: not installing pdem itself"
    exit 0
fi

spec=.
[ -n "$EXTRAS" ] && spec=".[${EXTRAS}]"
log "pip install -e '$spec'"
"${PIP[@]}" install -q -e "$spec"
log "done: $("$VPY" -c 'import h5py, mpi4py; print("h5py", h5py.__version__, "mpi" if h5py.get_config().mpi else "serial", "| mpi4py", mpi4py.__version__)')"
