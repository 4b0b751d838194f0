"""Shared fixtures: the repository's example scenes, the `permap` binary that `cargo test --release`
builds (PERMAP_BIN overrides it), and the GPU policy of the Rust tests (no adapter: a loud skip;
with PERMAP_REQUIRE_GPU=1 a failure)."""
import os
import pathlib
import subprocess

import pytest

import permap

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENES = ROOT / "examples" / "scenes"


def scene_path(name):
    return SCENES / name


@pytest.fixture(scope="session")
def permap_bin():
    path = pathlib.Path(os.environ.get("PERMAP_BIN", ROOT / "target" / "release" / "permap"))
    if not path.is_file():
        pytest.fail(f"{path}: the permap binary is missing; run `cargo build --release` (or set PERMAP_BIN)")
    return path


@pytest.fixture(scope="session")
def cli(permap_bin):
    """Runs `permap ARGS...` and returns its stdout; a failure fails the test with its stderr."""

    def run(*args):
        done = subprocess.run([str(permap_bin), *map(str, args)], capture_output=True, text=True)
        if done.returncode != 0:
            pytest.fail(f"permap {' '.join(map(str, args))} failed ({done.returncode}):\n{done.stderr}")
        return done.stdout

    return run


def gpu_or_skip():
    """An Evaluator("gpu"), or a loud skip (a failure under PERMAP_REQUIRE_GPU=1)."""
    try:
        return permap.Evaluator("gpu")
    except permap.NoAdapterError as e:
        if os.environ.get("PERMAP_REQUIRE_GPU") == "1":
            pytest.fail(f"PERMAP_REQUIRE_GPU=1 but no GPU adapter: {e}")
        pytest.skip(f"SKIP: no GPU adapter ({e}); install Mesa's lavapipe, or set PERMAP_REQUIRE_GPU=1 to fail")


def evaluator(backend):
    return gpu_or_skip() if backend == "gpu" else permap.Evaluator(backend)


@pytest.fixture(scope="session")
def experiment_log(cli, tmp_path_factory):
    """`experiment_log(world, methods)`: the measurement log of `permap experiment --log` (both
    tasks, 2 environments of 6 steps, the CPU path), made once per (world, methods)."""
    made = {}

    def make(world="circles", methods="Complete"):
        if (world, methods) not in made:
            folder = tmp_path_factory.mktemp(f"log-{world}-{methods.replace(',', '-')}")
            log = folder / "run.jsonl"
            cli("experiment", "--task", "all", "--world", world, "--envs", 2, "--steps", 6, "--methods", methods,
                "--candidates", 30, "--no-plots", "--backend", "cpu", "--out", folder / "out", "--log", log)
            made[(world, methods)] = log
        return made[(world, methods)]

    return make
