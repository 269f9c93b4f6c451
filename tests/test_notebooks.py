"""Every notebook runs top to bottom in a real Jupyter kernel (nbclient), at a smaller scale than a reader's.

Each notebook sets its scale parameters in its first code cell; ``SCALE`` below names smaller values, injected as a
cell right after that one (each name must be assigned there, so a renamed parameter fails here instead of being
ignored). The kernels run as a user's would (this checkout's ``stjax``, no display, the machine's own devices: the
test session's forced host-device count is not passed on), all of them at once: each runs its own process, and most
of their time is single-threaded XLA compilation, so on a machine with several cores they overlap. The kernels
compile with XLA's backend optimisation level 0 (``FAST_COMPILE``): at these scales the programs run for well under
a second and compiling them is what costs; level 0 cut the CPU time of one compilation (the quick start's gradient
through the loop) from 45 s to 31 s, with the same results to the last digits.
"""

import os
import re
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FAST_COMPILE = "--xla_backend_optimization_level=0"
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
SCALE = {
    "01_quickstart.ipynb": {"HORIZON": 0.8, "N": 4},
    "02_monte_carlo.ipynb": {"N": 32, "HORIZON": 0.6, "TRANSIENT": 0.3},
    "03_exoskeleton.ipynb": {"HORIZON": 2.5},
    "04_tuning.ipynb": {"N_MAP": 12, "ITERATIONS": 2, "TRAIN_BATCH": 2, "TRAIN_HORIZON": 0.2, "N_HELDOUT": 8,
                        "HELDOUT_HORIZON": 5.2},
}
EXPECTED = {"01_quickstart.ipynb", "02_monte_carlo.ipynb", "03_exoskeleton.ipynb", "04_tuning.ipynb"}


def _prepared(path):
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(path, as_version=4)
    first = next(i for i, c in enumerate(nb.cells) if c.cell_type == "code")
    scale = SCALE.get(path.name, {})
    for name in scale:
        assert re.search(rf"^[\w\s,]*\b{name}\b[\w\s,]*=", nb.cells[first].source, re.M), \
            f"{path.name}: {name} is not set in the first code cell"
    if scale:
        nb.cells.insert(first + 1, nbformat.v4.new_code_cell(
            "# injected by tests/test_notebooks.py: a smaller scale\n"
            + "\n".join(f"{k} = {v!r}" for k, v in scale.items())))
    return nb


def _execute(path, workdir):
    nbclient = pytest.importorskip("nbclient")
    nb = _prepared(path)
    client = nbclient.NotebookClient(nb, timeout=1200, kernel_name="python3",
                                     resources={"metadata": {"path": str(workdir)}})
    client.execute()  # raises CellExecutionError naming the cell and the exception
    return nb


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """Every notebook executed once, concurrently: name -> executed notebook or the exception it raised."""
    pytest.importorskip("nbformat")
    pytest.importorskip("nbclient")
    env = {"PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), "MPLBACKEND": "Agg",
           "XLA_FLAGS": FAST_COMPILE}
    old = {k: os.environ.get(k) for k in env}
    for k, v in env.items():  # the kernels inherit it
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    try:
        def run(path):
            try:
                return _execute(path, tmp_path_factory.mktemp(path.stem))
            except Exception as e:  # noqa: BLE001 - reported by the notebook's own test
                return e

        with ThreadPoolExecutor(max_workers=len(NOTEBOOKS)) as pool:
            done = dict(zip([p.name for p in NOTEBOOKS], pool.map(run, NOTEBOOKS)))
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return done


@pytest.mark.slow  # four Jupyter kernels, each compiling its notebook's programs: `pytest -m slow`
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, executed):
    nb = executed[path.name]
    if isinstance(nb, Exception):
        raise nb
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors


def test_the_four_notebooks_exist_and_use_only_the_public_api():
    nbformat = pytest.importorskip("nbformat")
    assert {p.name for p in NOTEBOOKS} >= EXPECTED
    for p in NOTEBOOKS:
        src = "\n".join(c.source for c in nbformat.read(p, as_version=4).cells if c.cell_type == "code")
        # stjax's public names only: `stjax.NAME` of the package, the tuning library `stjax.tune` (not its modules)
        # and the command line's entry point
        private = (re.findall(r"(?:from|import)\s+stjax\.(?!cli\b|tune\b(?!\.))[\w.]+", src)
                   + re.findall(r"stjax\._\w+", src))
        assert not private, (p.name, private)
