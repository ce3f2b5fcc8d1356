"""Solving: the closed-box furnace, output arrays, progress, jobs, cancel, Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

import scenes
import sthr

# The closed box with uniform Le and rho has L = Le / (1 - rho) exactly; the solver's own test
# of this case uses a relative tolerance of 1e-3.
RTOL = 1e-3
STATS_KEYS = {
    "method", "order", "elements", "leaves", "links", "iterations", "converged",
    "total_seconds", "threads", "skipped_faces",
}


@pytest.fixture(scope="module")
def box_solution():
    scene = scenes.closed_box_scene(frames=4, emission=1.0, rho=0.5)
    return sthr.solve(scene, sthr.Settings())


def test_closed_box_radiance(box_solution):
    rad = box_solution.corner_radiance(0)
    np.testing.assert_allclose(rad, 2.0, rtol=RTOL)


def test_final_gather_keeps_the_closed_box_uniform():
    # Read by final gather, each corner sums its point form factors to the other faces, which add
    # up to 1 inside a closed box: L = Le / (1 - rho) at every corner, as for the leaf values.
    scene = scenes.closed_box_scene(frames=2, emission=1.0, rho=0.5)
    sol = sthr.solve(scene, sthr.Settings(final_gather=True))
    np.testing.assert_allclose(sol.corner_radiance(0), 2.0, rtol=RTOL)


def test_corner_radiance_array(box_solution):
    rad = box_solution.corner_radiance(0)
    assert isinstance(rad, np.ndarray)
    assert rad.dtype == np.float32
    assert rad.shape == (4, 24, 3)
    assert rad.flags.c_contiguous
    assert box_solution.corner_count(0) == 24
    # a fresh array each call: writing to one does not change the solution
    rad[:] = -1.0
    assert box_solution.corner_radiance(0).min() > 0


def test_solution_metadata(box_solution):
    assert box_solution.frame_count == 4
    assert box_solution.frame_start == 1
    assert box_solution.fps == 24.0
    assert box_solution.object_count == 1
    assert box_solution.object_name(0) == "Box"
    with pytest.raises(IndexError):
        box_solution.object_name(1)
    with pytest.raises(IndexError):
        box_solution.corner_radiance(3)


def test_radiance_at(box_solution):
    for face in range(6):
        for frame in (0, 3):
            r = box_solution.radiance_at(0, face, 0.5, 0.5, frame)
            assert isinstance(r, tuple) and len(r) == 3
            np.testing.assert_allclose(r, 2.0, rtol=RTOL)
    with pytest.raises(IndexError):
        box_solution.radiance_at(0, 6, 0.5, 0.5, 0)
    with pytest.raises(IndexError):
        box_solution.radiance_at(0, 0, 0.5, 0.5, 4)


def test_stats(box_solution):
    stats = box_solution.stats
    assert isinstance(stats, dict)
    missing = STATS_KEYS - set(stats)
    assert not missing, f"missing stats keys: {missing}"
    assert stats["order"] == 2
    assert stats["method"] == "space_time"
    assert stats["converged"] is True


def test_emission_scale_scales_result():
    scene = scenes.closed_box_scene(frames=2, emission=1.0, rho=0.5, emission_scale=[0.25])
    rad = sthr.solve(scene).corner_radiance(0)
    np.testing.assert_allclose(rad, 0.5, rtol=RTOL)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_closed_box_each_order_and_method(order):
    scene = scenes.closed_box_scene(frames=3, emission=2.0, rho=0.25)
    for method in ("space_time", "frame_by_frame"):
        sol = sthr.solve(scene, sthr.Settings(order=order, method=method))
        np.testing.assert_allclose(sol.corner_radiance(0), 2.0 / 0.75, rtol=RTOL)


def test_progress_callback_called_on_caller_thread():
    calls = []
    caller = threading.get_ident()

    def progress(fraction, message):
        calls.append((fraction, message, threading.get_ident()))

    sthr.solve(scenes.closed_box_scene(frames=2), progress=progress)
    assert calls, "the progress callback was never called"
    fractions = [c[0] for c in calls]
    assert all(0.0 <= f <= 1.0 for f in fractions)
    assert fractions == sorted(fractions)
    assert fractions[-1] == 1.0
    assert all(isinstance(c[1], str) for c in calls)
    assert all(c[2] == caller for c in calls)


def test_progress_callback_error_cancels_and_propagates(large_scene):
    class Stop(Exception):
        pass

    phases = []

    def progress(fraction, message):
        phases.append(message)
        raise Stop("user abort")

    t0 = time.monotonic()
    with pytest.raises(Stop, match="user abort"):
        sthr.solve(large_scene, progress=progress)
    elapsed = time.monotonic() - t0
    # the callback first runs after ~50 ms; the solve must then stop within the 2 s budget
    assert len(phases) == 1
    assert elapsed < 2.1, f"the solve took {elapsed:.2f} s to stop during phase {phases[0]!r}"


def test_bad_progress_argument():
    with pytest.raises(TypeError, match="callable"):
        sthr.solve(scenes.closed_box_scene(), progress=42)


def test_job_progress_rises_to_one_and_result():
    job = sthr.solve_async(scenes.closed_box_scene(frames=4), sthr.Settings())
    seen = []
    deadline = time.monotonic() + 120
    while not job.done and time.monotonic() < deadline:
        seen.append(job.progress)
        assert isinstance(job.message, str)
        time.sleep(0.005)
    assert job.done
    seen.append(job.progress)
    assert seen == sorted(seen)
    assert seen[-1] == 1.0
    sol = job.result()
    np.testing.assert_allclose(sol.corner_radiance(0), 2.0, rtol=RTOL)
    # result() can be called again and gives the same data
    np.testing.assert_array_equal(job.result(timeout=0).corner_radiance(0), sol.corner_radiance(0))
    assert not job.cancelled
    assert "done" in repr(job)


def test_job_errors_are_reraised():
    job = sthr.solve_async(sthr.Scene(frame_count=2))
    with pytest.raises(sthr.InvalidSceneError):
        job.result(timeout=30)
    assert job.done
    with pytest.raises(sthr.InvalidSceneError):  # and again
        job.result()


def test_cancel_large_job_is_prompt(large_scene):
    job = sthr.solve_async(large_scene, sthr.Settings.production())
    time.sleep(0.5)
    assert not job.done, "the large job finished before it could be cancelled; make it larger"
    with pytest.raises(TimeoutError):
        job.result(timeout=0.05)
    phase = job.message
    t0 = time.monotonic()
    job.cancel()
    assert job.cancelled
    with pytest.raises(sthr.CancelledError):
        job.result(timeout=20)
    elapsed = time.monotonic() - t0
    assert elapsed < 2.0, f"cancel during the solver phase {phase!r} took {elapsed:.2f} s"
    assert job.done


def test_solve_releases_the_gil(large_scene):
    """While a blocking solve runs in another Python thread, this thread keeps running."""
    stop = threading.Event()
    outcome = {}

    def progress(fraction, message):
        if stop.is_set():
            raise RuntimeError("stop requested by the test")

    def worker():
        try:
            sthr.solve(large_scene, sthr.Settings.production(), progress=progress)
            outcome["result"] = "finished"
        except RuntimeError as exc:
            outcome["result"] = str(exc)

    th = threading.Thread(target=worker)
    th.start()
    ticks = 0
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        time.sleep(0.001)
        ticks += 1
    stop.set()
    th.join(timeout=10)
    assert not th.is_alive(), "the solve did not stop after its callback raised"
    assert ticks > 100, f"only {ticks} ticks in 0.5 s: the solve holds the GIL"
    assert outcome.get("result") == "stop requested by the test", outcome


CTRL_C_CHILD = textwrap.dedent(
    """
    import faulthandler, signal, sys, time
    sys.path.insert(0, {here!r})
    import scenes, sthr
    scene = scenes.large_animated_scene()
    # Ctrl-C as in a terminal, however the test run was started: a job started in the
    # background by a non-interactive shell inherits SIGINT ignored, and Python keeps that.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    # For a failure report: how SIGINT reaches this process, and where it is 15 s on.
    blocked = sorted(int(x) for x in signal.pthread_sigmask(signal.SIG_BLOCK, []))
    print("SIGINT handler", signal.getsignal(signal.SIGINT), "blocked", blocked,
          file=sys.stderr, flush=True)
    faulthandler.dump_traceback_later(15, file=sys.stderr)
    print("READY", flush=True)
    t0 = time.monotonic()
    try:
        sthr.solve(scene, sthr.Settings.production())
        print("FINISHED", time.monotonic() - t0, flush=True)
    except KeyboardInterrupt:
        print("INTERRUPTED", time.monotonic(), flush=True)
    """
)


@pytest.mark.skipif(os.name != "posix", reason="needs SIGINT")
def test_ctrl_c_cancels_blocking_solve():
    here = os.path.dirname(__file__)
    proc = subprocess.Popen(
        [sys.executable, "-c", CTRL_C_CHILD.format(here=here)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "READY"
        time.sleep(0.7)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
            pytest.fail(f"no answer 20 s after SIGINT: stdout {out!r}, stderr {err!r}")
        done = time.monotonic()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "INTERRUPTED" in out, (out, err)
    interrupted_at = float(out.split("INTERRUPTED")[1].split()[0])
    assert interrupted_at - sent < 2.0, f"Ctrl-C took {interrupted_at - sent:.2f} s to stop the solve"
    assert done - sent < 5.0
    assert proc.returncode == 0, err
