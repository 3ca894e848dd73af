"""Long runs never lose work: incremental atomic output, kill a real process, resume.

A run killed mid-way (SIGTERM or SIGKILL) must leave a readable file holding every
finished chunk, and ``jaxnodule run --resume FILE`` must then give the same frames, bit
for bit, as a run that was never interrupted.
"""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from jaxnodule.internal import Frames, read_run
from jaxnodule.internal import run_main as run_main

ARGS = ["small", "--t-end", "4", "--chunk-frames", "1", "--quiet"]
TOTAL = 25  # 4 h at 10 min


def _frames_done(path):
    try:
        return read_run(path).meta["frames_done"]
    except (ValueError, OSError, KeyError):
        return 0


def _start_and_kill(path, sig, at_least=3):
    env = dict(os.environ, JAX_PLATFORMS="cpu", OPENBLAS_NUM_THREADS="1")
    env.pop("XLA_FLAGS", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxnodule.cli", "run", *ARGS, "--out", str(path)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    t0 = time.time()
    while _frames_done(path) < at_least:
        if proc.poll() is not None or time.time() - t0 > 300:
            out, err = proc.communicate()
            pytest.fail(f"run ended before it could be interrupted: {err.decode()[-2000:]}")
        time.sleep(0.02)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    return proc.returncode, err.decode()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = tmp_path_factory.mktemp("ref") / "ref.npz"
    assert run_main([*ARGS, "--out", str(path)]) == 0
    rf = read_run(str(path))
    assert rf.meta["complete"] and rf.meta["frames_done"] == TOTAL
    return rf


def _assert_same_frames(a, b):
    for name in Frames._fields:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_killed_run_keeps_finished_chunks_and_resumes_bit_for_bit(tmp_path, reference, sig):
    path = tmp_path / "run.npz"
    rc, err = _start_and_kill(path, sig)
    if sig == signal.SIGTERM:
        assert rc == 130, err[-2000:]
        assert "--resume" in err
    else:
        assert rc == -signal.SIGKILL
    part = read_run(str(path))  # readable, not truncated
    done = part.meta["frames_done"]
    assert not part.meta["complete"]
    assert 3 <= done < TOTAL
    assert part.frames.t.shape[0] == done
    # the finished chunks equal the reference's first frames
    _assert_same_frames(part.frames, Frames(*(a[:done] for a in reference.frames)))
    assert run_main(["--resume", str(path), "--quiet"]) == 0
    full = read_run(str(path))
    assert full.meta["complete"] and full.meta["frames_done"] == TOTAL
    _assert_same_frames(full.frames, reference.frames)


def test_run_file_is_self_describing(reference):
    m = reference.meta
    for key in ("version", "seed", "scene_toml", "platform", "jax", "params", "dtype"):
        assert key in m
    assert m["scene"] == "small" and m["seed"] == 0
    assert reference.frames.S.shape == (TOTAL,)
    json.dumps(m)  # plain JSON


def test_resume_of_a_complete_file_does_nothing(reference, tmp_path, capsys):
    path = tmp_path / "copy.npz"
    from jaxnodule.internal import write_run

    write_run(str(path), reference.meta, reference.frames, reference.fixed, reference.carry_leaves)
    assert run_main(["--resume", str(path)]) == 0
    assert "already complete" in capsys.readouterr().out


def test_resume_rejects_files_that_are_not_run_files(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(3))
    with pytest.raises(ValueError, match="not a readable jaxnodule run file"):
        run_main(["--resume", str(bad)])
    with pytest.raises(ValueError, match="does not exist"):
        run_main(["--resume", str(tmp_path / "missing.npz")])
