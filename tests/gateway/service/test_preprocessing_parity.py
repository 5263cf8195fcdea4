"""The gateway and the trainer produce the same network input from the same frames.

Both call `pcc.runtime.preprocessing.CirPreprocessor`; this checks the whole path on each side: the
trainer's `pcc.models.data.prepare` (streamed magnitudes, stored as float16) and the gateway's
ring buffer -> epoch -> `LoadedModel.tensor` (what inference feeds onnxruntime). The gateway
aligns a superframe's reports once, in the presence detector, and its chart's preprocessing takes
the residual from those (`AlignedReports`): the same tensor, to the bit, as aligning them again.
"""

from __future__ import annotations

import numpy as np
import pytest

from pcc.dataset import write_recording
from pcc.gateway.acquisition.recorder import replay_epochs
from pcc.gateway.contract import MeshSpec
from pcc.gateway.service.pipeline.inference import load_model
from pcc.models.data import background_from_recording, prepare
from pcc.runtime.preprocessing import COMPLEX_RESIDUAL, PREPROCESSING_KINDS
from pcc.runtime.presence import PresenceDetector
from tests.support.gateway import make_model_dir


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from pcc.simulator import load_person, load_scenario, simulate_recording

    rec = simulate_recording(load_scenario("office"), load_person("P2"), minutes=0.1, seed=4, pdr=False)
    path = tmp_path_factory.mktemp("parity") / "p2.h5"
    write_recording(path, rec)
    return path, rec


def served_model(path, rec, model_links, kind, model_dir):
    """The model the trainer fits on the recording (its constants in model.json, as `pcc train`
    writes them), loaded by the gateway on the recording's mesh; and the trainer's data."""
    # complex_residual subtracts an empty room: any background serves to compare the two sides
    background = background_from_recording(path, model_links)[0] if kind == COMPLEX_RESIDUAL else None
    trained = prepare(path, model_links, kind=kind, background=background)  # the trainer fits it on this recording
    make_model_dir(model_dir, links=model_links, first_path_tap=rec.meta.first_path_tap)
    from pcc.runtime.model_dir import load_model_dir, save_model_info

    info = load_model_dir(model_dir).info
    info.preprocessing = trained.preprocessor.to_info()
    save_model_info(model_dir, info)
    mesh = MeshSpec(links=tuple(rec.meta.links), first_path_tap=rec.meta.first_path_tap, rate_hz=rec.meta.rate_hz)
    return load_model(model_dir, mesh), trained


@pytest.mark.parametrize("kind", PREPROCESSING_KINDS)
@pytest.mark.parametrize("links", [None, ["2-5", "0-1", "3-4", "1-2"]], ids=["full", "subset-reordered"])
def test_gateway_and_trainer_tensors_agree(recording, tmp_path, links, kind):
    path, rec = recording
    model_links = links or rec.meta.links
    model, trained = served_model(path, rec, model_links, kind, tmp_path / "m")
    evaluated = prepare(path, model_links, preprocessor=model.preprocessor)  # what `pcc evaluate` feeds

    lost = rec.extras.get("link_lost")
    sel = [rec.meta.links.index(link) for link in model_links]
    n_complete = n_held = 0
    for epoch in replay_epochs(path):
        x = model.epoch_tensor(epoch)[0]
        i = epoch.seq
        if lost is None or not lost[i, sel].any():
            # float16 storage on the trainer's side: agreement to its rounding (2^-11 relative)
            np.testing.assert_allclose(x, trained.x[i].astype(np.float32), rtol=2**-10, atol=2**-14)
            np.testing.assert_array_equal(x.astype(np.float16), evaluated.x[i])
            n_complete += 1
        else:
            n_held += 1
    assert n_complete >= 0.9 * len(rec.t)
    print(f"{n_complete} complete frames identical; {n_held} frames with a lost link (held live, mean-filled in training)")


@pytest.mark.parametrize("links", [None, ["2-5", "0-1", "3-4", "1-2"]], ids=["full", "subset-reordered"])
def test_the_presence_detectors_alignment_gives_the_chart_the_same_tensor(recording, tmp_path, links):
    """The chart's input from the reports the presence detector aligned (all the mesh's links,
    the model's taken by index) is bit for bit the input the chart aligns itself, complete frames
    and frames with a lost link alike (np.array_equal: the FFTs of one link do not depend on the
batch's shape); aligned on another first-path tap, they are not used."""
    from pcc.runtime.background import AlignedReports

    path, rec = recording
    model, _ = served_model(path, rec, links or rec.meta.links, COMPLEX_RESIDUAL, tmp_path / "m")
    detector = PresenceDetector(None, shape=(len(rec.meta.links), model.info.window_taps))
    n_shared = 0
    for epoch in replay_epochs(path):
        fp_index = epoch.diag["fp_index"]
        detector.update(epoch.cir, epoch.usable_mask, fp_index, epoch.link_mask)
        shared = detector.last_aligned
        assert shared is not None and shared.first_path_tap == rec.meta.first_path_tap
        own = model.epoch_tensor(epoch)
        assert np.array_equal(model.epoch_tensor(epoch, shared), own, equal_nan=True)
        # the shared reports are what the chart subtracts from (not aligned again) ...
        halved = AlignedReports(0.5 * shared.reports, shared.first_path_tap)
        assert not np.array_equal(model.epoch_tensor(epoch, halved), own, equal_nan=True)
        # ... unless they were aligned on another tap
        elsewhere = AlignedReports(np.zeros_like(shared.reports), shared.first_path_tap + 1)
        assert np.array_equal(model.epoch_tensor(epoch, elsewhere), own, equal_nan=True)
        n_shared += 1
    assert n_shared == len(rec.t)
