# pdem on Debian 12 with OpenMPI and parallel HDF5.
#   docker build -t pdem .
#   docker run --rm -v "$PWD/results:/opt/pdem/results" pdem            # make demo
#   docker run --rm pdem make test
FROM python:3.11-slim-bookworm

ENV DEBIAN_FRONTEND=noninteractive \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    OMPI_ALLOW_RUN_AS_ROOT=1 \
    OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
# no blanket oversubscription: the Makefile adds --oversubscribe when the ranks outnumber the cores

# Same package list as scripts/setup.sh installs on a bare Debian machine.
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
        make git build-essential \
        openmpi-bin libopenmpi-dev libhdf5-openmpi-dev pkg-config \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/pdem

# Venv + MPI h5py first, in their own layer, so code changes don't rebuild h5py.
COPY pyproject.toml ./
COPY scripts/setup.sh scripts/
RUN PDEM_SETUP_SKIP_PROJECT=1 bash scripts/setup.sh

COPY . .
# The full setup (reuses the venv and h5py above); the stamp tells make it is done.
RUN bash scripts/setup.sh && touch .venv/.pdem-setup-done

CMD ["make", "demo"]
