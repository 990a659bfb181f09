#!/usr/bin/env bash
# Makes sure libtorch 2.11.0 (the one tch 0.24 binds) is installed, from the PyPI package
# torch==2.11.0, in a virtual environment outside the repository, and prints the environment
# a build needs. Reuses the environment when it is already there.
#
#   eval "$(bash scripts/torch-env.sh)"   # sets LIBTORCH_USE_PYTORCH, VIRTUAL_ENV and PATH for torch-sys
#
# GEOID_VENV chooses the environment's folder (default ~/.cache/geoid/torch-2.11.0).
# GEOID_DEV_TOOLS=1 also installs what the fixture generators need (diffusers, transformers).
set -euo pipefail
venv=${GEOID_VENV:-$HOME/.cache/geoid/torch-2.11.0}
want=2.11.0
python=${PYTHON:-python3}
if [ ! -x "$venv/bin/python" ]; then
  echo "creating $venv" >&2
  "$python" -m venv "$venv" >&2
fi
have=$("$venv/bin/python" -c 'import torch; print(torch.__version__.split("+")[0])' 2>/dev/null || true)
if [ "$have" != "$want" ]; then
  echo "installing torch==$want into $venv (about 4.6 GB with its CUDA wheels)" >&2
  "$venv/bin/pip" install -q --disable-pip-version-check "torch==$want" numpy >&2
fi
if [ "${GEOID_DEV_TOOLS:-0}" = 1 ]; then
  "$venv/bin/python" -c 'import diffusers, transformers' 2>/dev/null ||
    "$venv/bin/pip" install -q --disable-pip-version-check diffusers transformers safetensors >&2
fi
echo "export LIBTORCH_USE_PYTORCH=1"
echo "export VIRTUAL_ENV=\"$venv\""
echo "export PATH=\"$venv/bin:\$PATH\""
