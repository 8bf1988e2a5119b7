"""``notebooks/tour.ipynb`` runs top to bottom on a tiny tracked take (nbclient, kernel python3)."""

from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "tour.ipynb"
FAST = ["sampler.isa.iterations=2", "sampler.isa.extra_particles=6", "refine.outer_iterations=1",
        "refine.sweeps=10", "window.stride=3"]


@pytest.fixture(scope="module")
def tracked(tiny_take, tmp_path_factory):
    import torch

    from mocap.config import load_config
    from mocap.evaluate import evaluate
    from mocap.track.config import TrackConfig
    from mocap.track.run import TrackRequest, track

    out = tmp_path_factory.mktemp("tour") / "result"
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        track(TrackRequest(take=tiny_take, out=out, init="gt", frames=(0, 4), progress=False),
              load_config(TrackConfig, None, FAST))
    finally:
        torch.set_num_threads(n)
    evaluate(out, tiny_take, plot=False)
    return tiny_take, out


def test_tour_notebook_runs_top_to_bottom(tracked, tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    take, result = tracked
    assert (result / "overlays").is_dir()
    monkeypatch.setenv("MOCAP_TOUR_TAKE", str(take))
    monkeypatch.setenv("MOCAP_TOUR_RESULT", str(result))
    monkeypatch.setenv("MOCAP_TOUR_FRAME", "2")
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=240, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 5  # overlays, skeleton, error curve, 1-D and 2-D landscapes
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "marker error mean" in text and "frame of the skeleton and the landscape: 2" in text
    assert "model-view + view-view: minimum at offsets" in text
