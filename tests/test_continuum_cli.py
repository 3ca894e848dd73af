"""CLI ``jaxnodule dispersion`` (continuum._cli.main) and the dispersion notebook."""

import os
import pathlib

import pytest

from jaxnodule.internal import dispersion_main as main

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_unknown_set_name_is_a_clear_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--set", "Estar=3", "--out", "x.png"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Estar" in err and "valid names are E, C, alpha, rho0, F_star, D_rho" in err


def test_bad_value_and_bad_syntax(capsys):
    with pytest.raises(SystemExit):
        main(["--set", "E=abc", "--out", "x.png"])
    assert "not a number" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--set", "E", "--out", "x.png"])
    assert "NAME=VALUE" in capsys.readouterr().err
    assert main(["--set", "alpha=-1", "--out", "x.png"]) == 2
    assert "alpha" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_writes_plot_and_table(tmp_path, capsys):
    out = tmp_path / "disp.png"
    assert main(["--set", "E=5", "--set", "F_star=1.5", "--out", str(out)]) == 0
    assert out.exists() and out.stat().st_size > 1000
    text = capsys.readouterr().out
    assert "E=5" in text and "F_star=1.5" in text
    rows = [r.split() for r in text.splitlines() if r and not r.startswith(("#", " " * 5 + "q"))]
    rows = [r for r in rows if len(r) == 5]
    assert len(rows) == 5
    for _q, spa, spn, sma, smn in (map(float, r) for r in rows):
        assert spn == pytest.approx(spa, rel=1e-3) and smn == pytest.approx(sma, rel=1e-3)


@pytest.mark.slow
def test_notebook_executes_top_to_bottom():
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(ROOT / "notebooks" / "03_dispersion.ipynb", as_version=4)
    env_before = os.environ.get("JAXNODULE_SMALL")
    os.environ["JAXNODULE_SMALL"] = "1"
    try:
        client = nbclient.NotebookClient(
            nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}
        )
        client.execute()
    finally:
        if env_before is None:
            os.environ.pop("JAXNODULE_SMALL", None)
        else:
            os.environ["JAXNODULE_SMALL"] = env_before
    errors = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]
    assert not errors
