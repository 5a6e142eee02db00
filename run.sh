#!/usr/bin/env bash
# Set up mjx_legs in ./.venv (Python 3.12) if needed, then run one of:
#   bash run.sh            the quick study on CPU (intact, amputation, baselines on the 6-legged
#                          robot, 30 s trials, MuJoCo's C engine): results, figures and claims
#                          under results/quick
#   bash run.sh test       the test suite
#   bash run.sh -- CMD...  any command inside the environment (e.g. bash run.sh -- mjx-legs walk --robots 6)
set -euo pipefail
cd "$(dirname "$0")"

find_python() {
  # Python 3.12: the version the committed results and the version pins (constraints.txt) were
  # made with. A pyenv shim may exist for a version it cannot run, so each candidate is run.
  for c in python3.12 python3; do
    if command -v "$c" >/dev/null 2>&1 &&
      "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' 2>/dev/null; then
      echo "$c"; return
    fi
  done
  # pyenv installs without a global shim
  if command -v pyenv >/dev/null 2>&1; then
    for v in $(pyenv versions --bare 2>/dev/null | grep -E '^3\.12\.' | sort -rV); do
      echo "env PYENV_VERSION=$v python3"; return
    done
  fi
  echo "mjx_legs needs Python 3.12 (jax >= 0.11.2); none found" >&2
  exit 1
}

if [ ! -x .venv/bin/python ] || ! .venv/bin/python -c 'import mjx_legs, pytest' 2>/dev/null; then
  py=$(find_python)
  $py -m venv .venv
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -c constraints.txt -e ".[test]"
fi
export PATH="$PWD/.venv/bin:$PATH"
# MJX compiles each model shape once; keep compiled programs between runs.
export JAX_COMPILATION_CACHE_DIR="${JAX_COMPILATION_CACHE_DIR:-$PWD/.jax_cache}"

case "${1:-study}" in
  study)
    shift || true
    out=results/quick
    for kind in intact amputation baselines; do
      python -m mjx_legs.cli study --kind "$kind" --preset quick --engine c --out "$out" \
        --intact "$out" "$@"
    done
    exec python -m mjx_legs.cli report "$out" ;;
  test) shift; exec python -m pytest "$@" ;;
  --) shift; exec "$@" ;;
  *) echo "usage: bash run.sh [study|test|-- CMD...]" >&2; exit 2 ;;
esac
