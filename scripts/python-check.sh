#!/usr/bin/env bash
# The Python bindings as a user gets them: a fresh venv, `pip install
# ./crates/python` (maturin builds the wheel from a clean checkout), then
# their tests (crates/python/tests, pytest); then the same wheel built with
# the test hooks (the cargo feature test-hooks: `quadtune._panic`), which
# the public one must not have, and the tests of the hooks
# (tests/test_hooks.py; only the extension crate is rebuilt for it).
# PROFILE is the cargo profile
# of the wheel's build, release (what pip builds) unless given. The wheel
# cannot reuse what `cargo test` compiled: maturin builds the one package,
# so cargo unifies shared dependencies' features otherwise than for the
# whole workspace, and a target built with the test profile is a test
# harness.
#
#   scripts/python-check.sh [PROFILE]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
profile=${1:-release}
python=${PYTHON:-python3}
command -v "$python" >/dev/null || { echo "python-check: no $python" >&2; exit 2; }

venv=$(mktemp -d)
trap 'rm -rf "$venv"' EXIT
"$python" -m venv "$venv"
MATURIN_PEP517_ARGS="--profile $profile" \
  "$venv/bin/pip" install -q --disable-pip-version-check "$root/crates/python" pytest
cd "$root/crates/python"
"$venv/bin/python" -c 'import quadtune; print("python-check: quadtune", quadtune.__version__, "from", quadtune.__file__)'
"$venv/bin/python" -m pytest -q -p no:cacheprovider tests
MATURIN_PEP517_ARGS="--profile $profile --features test-hooks" \
  "$venv/bin/pip" install -q --disable-pip-version-check --force-reinstall --no-deps "$root/crates/python"
QUADTUNE_TEST_HOOKS=1 "$venv/bin/python" -m pytest -q -p no:cacheprovider tests/test_hooks.py
