"""Long calls release the GIL: a Python thread keeps running while the evaluator, the planner, the
experiment and the calibration work."""
import threading
import time

import pytest

import permap


def ticks_during(call):
    """Runs `call` while a Python thread counts; returns (seconds the call took, ticks the thread
    made inside the middle 80% of the call)."""
    stamps = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            stamps.append(time.perf_counter())
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t.start()
    time.sleep(0.05)
    start = time.perf_counter()
    call()
    end = time.perf_counter()
    stop.set()
    t.join()
    span = end - start
    inside = [s for s in stamps if start + 0.1 * span < s < end - 0.1 * span]
    return span, len(inside)


@pytest.fixture(scope="module")
def workload():
    return permap.standard_workload(100_000)


@pytest.mark.parametrize("call", ["utility", "log_psi", "best", "grid", "plan", "experiment", "calibrate"])
def test_a_python_thread_runs_during_a_long_call(workload, call):
    import numpy as np

    scene, cands = workload
    ev = permap.Evaluator("reference")
    # Each call at `size` times its base work, grown until one call is long enough to tell.
    calls = {
        "utility": lambda size: ev.utility(scene, np.tile(cands, (size, 1))),
        "log_psi": lambda size: ev.log_psi(scene, np.tile(cands, (size, 1))),
        "best": lambda size: ev.best(scene, np.tile(cands, (size, 1))),
        "grid": lambda size: ev.log_psi_grid(scene, resolution=300 * size),
        "plan": lambda size: permap.plan(scene, (5.0, 5.0, 0.0), samples=100_000 * size, evaluator=ev),
        "experiment": lambda size: permap.experiment(task="metric", envs=10 * size, steps=50, backend="reference", plots=False),
        "calibrate": lambda size: permap.calibrate("metric", envs=2 * size, steps=20, backend="reference"),
    }
    size = 1
    while True:
        span, ticks = ticks_during(lambda: calls[call](size))
        if span > 0.3 or size >= 8:
            break
        size *= 2
    assert span > 0.2, f"the call took {span:.3f} s at {size} times its base work, too short to tell"
    # With the GIL held the thread would make no tick at all inside the call; sleeping 1 ms a
    # tick, it makes hundreds a second when it runs.
    assert ticks >= 0.8 * span * 100, f"{ticks} ticks in {span:.3f} s"
