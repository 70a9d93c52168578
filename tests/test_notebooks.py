"""The notebooks run from top to bottom (nbclient, a fresh kernel, in a scratch folder) and
draw their figures."""

from pathlib import Path

import nbclient
import nbformat
import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
CASES = [
    ("calibrate_drum.ipynb", ("calibrate_fit.png", "calibrate_loss.png", "calibrate_chi.png")),
    ("parameter_study.ipynb", ("study_M_fill40.png", "study_final_M.png", "study_rate.png")),
    ("drums.ipynb", ("drums_shapes.png", "drums_speed.png")),
    ("bladed_mixers.ipynb", ("mixers_bed.png", "mixers_speed_pdf.png")),
    pytest.param("prescribed_drum.ipynb", ("drum_M.png", "drum_snapshots.png"), marks=pytest.mark.slow),
]


@pytest.mark.heavy
@pytest.mark.parametrize("name, figures", CASES)
def test_notebook_runs_and_draws_its_figures(name, figures, tmp_path):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    for fig in figures:
        assert (tmp_path / fig).stat().st_size > 1000, fig
    images = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if "image/png" in o.get("data", {})
    ]
    assert images, "no figure displayed"
