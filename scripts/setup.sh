#!/usr/bin/env bash
# One-time (idempotent) set-up of a fresh machine: virtual environment, CPU torch, the package with
# its test extras, and WordNet for NLTK/nlpaug from Debian's packages (no hub or NLTK download needed).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
. .venv/bin/activate
python -m pip install --quiet --upgrade pip
# torch first and pinned: an unpinned torch pulls a multi-GB CUDA build.
python -m pip install --quiet torch==2.13.0
python -m pip install --quiet -e ".[test,slurm]" torch==2.13.0
# WordNet 3.0 into the venv's own nltk_data folder (NLTK searches <sys.prefix>/nltk_data).
NLTK_DATA="$(python -c 'import sys; print(sys.prefix)')/nltk_data" bash scripts/install_wordnet.sh
