"""End-to-end: the CLI writes a self-describing output; notebooks execute at small size."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_cli_run_writes_npz_and_png(tmp_path):
    out = tmp_path / "run.npz"
    cmd = [
        sys.executable,
        "-m",
        "jaxnodule.cli",
        "run",
        "--t-end",
        "0.5",
        "--n",
        "64",
        "--box",
        "8",
        "--seed",
        "3",
        "--quiet",
        "--out",
        str(out),
        "--set",
        "F_star=3",
    ]
    # the persistent compile cache is on by default in process (conftest switches it off
    # for the suite; here it points at a folder of this test's own)
    cache = tmp_path / "xla"
    env = dict(os.environ, JAXNODULE_COMPILE_CACHE=str(cache))
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr
    # Executables of at least 1 s of compile are written: the initial packing's, and the
    # event loop's (jit_run) and its start's (jit_init), which hold no host callback
    # since the kinetic triangulation's Qhull rebuild runs in simulate's driver
    # (SimConfig.rebuild="auto"; JAX does not persist executables with host callbacks)
    entries = [p for p in cache.rglob("*") if p.is_file()]
    assert entries and max(p.stat().st_size for p in entries) > 100_000
    names = [p.name for p in entries]
    assert any(n.startswith("jit_run-") for n in names), names
    assert any(n.startswith("jit_init-") for n in names), names
    data = np.load(out)
    meta = json.loads(str(data["meta"]))
    assert meta["seed"] == 3 and meta["params"]["F_star"] == 3.0
    assert "platform" in meta and "jax" in meta
    # the default scene runs in leap mode; the metadata and the last lines must say so
    assert (meta["leap_tau"], meta["leap_substeps"]) == (0.2, 2)
    assert meta["mode"].startswith("leap (approximate): windows of tau = 0.2 (2 min), 2 sub")
    assert "--leap-tau 0 runs exact mode" in meta["mode"]
    assert f"mode: {meta['mode']}" in proc.stdout
    assert data["S"].shape == (4,)  # frames at 0, 10, 20, 30 min
    assert np.all(np.isfinite(data["r"]))
    assert (tmp_path / "run.png").stat().st_size > 10_000


def test_cli_exact_mode_is_named_and_drops_the_scenes_substeps():
    from jaxnodule.internal import mode_description, run_build_parser, scene_from_args

    scene = scene_from_args(run_build_parser().parse_args(["--leap-tau", "0"]))
    assert (scene.numerics.leap_tau, scene.numerics.leap_substeps) == (0.0, 1)
    assert mode_description(scene.numerics).startswith("exact")
    kept = scene_from_args(run_build_parser().parse_args(["--leap-tau", "0.5"]))
    assert (kept.numerics.leap_tau, kept.numerics.leap_substeps) == (0.5, 2)


def test_cli_rejects_unknown_parameter(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "jaxnodule.cli",
        "run",
        "--set",
        "Fstar=3",
        "--quiet",
        "--out",
        str(tmp_path / "x.npz"),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    assert "unknown parameter 'Fstar'" in proc.stderr and "F_star" in proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "notebooks").glob("*.ipynb")))
def test_notebook_executes(name, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(ROOT / "notebooks" / name, as_version=4)
    # the kernel inherits the environment; monkeypatch restores it for the other tests
    monkeypatch.setenv("JAXNODULE_SMALL", "1")
    NotebookClient(
        nb,
        timeout=600,
        kernel_name="python3",
        resources={"metadata": {"path": str(ROOT / "notebooks")}},
    ).execute()
