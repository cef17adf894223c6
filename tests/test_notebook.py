import os
import subprocess
import sys

import nbformat
from nbclient import NotebookClient

from tests.conftest import ROOT, TINY_OVERRIDES


def test_notebook_runs_top_to_bottom(tmp_path):
    run = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "tsc.train", "scenario=strategy", "heuristic=rl_test", "rollouts=test",
                           "num_seeds=2", "logger=none", f"hydra.run.dir={run}", *TINY_OVERRIDES],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    nb = nbformat.read(ROOT / "notebooks" / "inspect_rollouts.ipynb", as_version=4)
    os.environ["TSC_RUN"] = str(run)
    try:
        NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(ROOT / "notebooks")}}).execute()
    finally:
        del os.environ["TSC_RUN"]
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    html = "".join(o.get("data", {}).get("text/html", "") for o in outputs)
    assert "black_box_state (hidden)" in html and "why: Q(learned, query)" in html
    assert any("image/png" in o.get("data", {}) for o in outputs)
