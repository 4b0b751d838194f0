#!/usr/bin/env bash
# The test command (README, .ci/run): the Rust tests, then the Python package built from this tree
# into a temporary virtual environment (maturin, release) and its pytest suite (python/tests),
# which compares the package with the `permap` binary that `cargo test --release` built, and mypy
# over the package's type stub and those tests.
# The caller's environment passes through (e.g. PERMAP_REQUIRE_GPU=1). PYTHON picks the
# interpreter (default python3).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

cargo test --release

python=${PYTHON:-python3}
venv=$(mktemp -d "${TMPDIR:-/tmp}/permap-test-venv.XXXXXX")
trap 'rm -rf "$venv"' EXIT
"$python" -m venv "$venv"
export PATH="$venv/bin:$PATH"
pip_install() { pip install --quiet --disable-pip-version-check "$@"; }
pip_install "maturin==1.16.0" "numpy==2.4.6" "pytest==9.2.0" "dask[distributed]==2026.11.0" "mypy==2.5.0"
# The viz extra's rerun-sdk (pyproject.toml), so that test_viz.py runs rather than skips.
pip_install "rerun-sdk==0.41.0"
export PERMAP_REQUIRE_VIZ=1
start=$(date +%s)
# Builds the wheel with maturin (release; the target/ folder of the Rust tests is reused).
pip_install --no-build-isolation "$root"
echo "python package built and installed in $(( $(date +%s) - start )) s"
# From the tests' folder, so that `import permap` finds the installed package, not python/permap.
cd "$root/python/tests"
PERMAP_BIN="$root/target/release/permap" python -m pytest -q -p no:cacheprovider .
# The stub against the tests' use of it (the configuration is pyproject.toml's [tool.mypy]).
cd "$root"
python -m mypy --no-incremental
