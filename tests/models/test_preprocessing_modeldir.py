"""The shared preprocessing and model.json: what the gateway relies on."""

import json
import subprocess
import sys

import numpy as np
import pytest

from pcc.runtime.model_dir import IoInfo, ModelDirError, ModelInfo, load_model_dir, save_model_info
from pcc.runtime.preprocessing import CirPreprocessor, PreprocessingError

LINKS = ["0-1", "0-2", "1-2"]


def _cir(n, n_links=3, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n, n_links, 90)) + 1j * rng.normal(size=(n, n_links, 90))).astype(np.complex64)


def test_fit_scales_training_data_into_unit_interval_by_its_maximum():
    cir = _cir(50)
    pre = CirPreprocessor(links=LINKS).fit(cir)
    x = pre.transform(cir)
    assert x.dtype == np.float32 and x.shape == (50, 3, 90)
    assert x.min() >= 0 and x.max() == pytest.approx(1.0)
    np.testing.assert_allclose(x, np.abs(cir) / np.abs(cir).max(), rtol=1e-6)
    # a single frame keeps its 2-D shape, and brighter new data is clipped at clip_max
    frame = pre.transform(cir[0] * 10)
    assert frame.shape == (3, 90) and frame.max() == 1.0


def test_missing_links_take_the_training_mean_profile_and_links_are_reordered():
    cir = _cir(40)
    pre = CirPreprocessor(links=LINKS).fit(cir)
    mask = np.ones((2, 3), bool)
    mask[0, 1] = False
    frames = cir[:2].copy()
    frames[1, 2, 5] = np.nan  # a corrupt row counts as missing too
    x = pre.transform(frames, mask)
    np.testing.assert_allclose(x[0, 1], pre.fill_profile[1])
    np.testing.assert_allclose(x[1, 2], pre.fill_profile[2])
    np.testing.assert_allclose(pre.fill_profile, (np.abs(cir) / np.abs(cir).max()).mean(axis=0), rtol=1e-5)
    # a model trained on a subset, served by a mesh with more links in another order
    wide_links = ["1-2", "9-9", "0-1", "0-2"]
    wide = np.stack([frames[:, 2], frames[:, 0] * 0, frames[:, 0], frames[:, 1]], axis=1)
    np.testing.assert_allclose(pre.transform(wide, input_links=wide_links), pre.transform(frames))
    with pytest.raises(PreprocessingError, match="lacks the model's links"):
        pre.transform(frames, input_links=["0-1", "0-2", "2-3"])


def _fp_index(shape, seed=0):
    return np.random.default_rng(seed).integers(64 * 600, 64 * 700, size=shape).astype(np.uint16)


def _complex_residual(cir, **kw) -> CirPreprocessor:
    """A complex_residual preprocessor whose background is the mean aligned frame of `cir`."""
    from pcc.runtime.background import align_reports, empty_room_background

    background = empty_room_background(align_reports(cir, _fp_index(cir.shape[:2], seed=9), 5))
    return CirPreprocessor(links=LINKS, kind="complex_residual", background=background, first_path_tap=5, **kw)


def _fitted(kind):
    cir = _cir(40)
    if kind == "complex_residual":
        return _complex_residual(cir).fit(cir, fp_index=_fp_index(cir.shape[:2]))
    return CirPreprocessor(links=LINKS, kind=kind).fit(cir)


@pytest.mark.parametrize("kind", ["magnitude_global_max", "link_energy", "complex_residual"])
@pytest.mark.parametrize("input_links", [LINKS, ["1-2", "9-9", "0-1", "0-2"]], ids=["same-order", "wider-reordered"])
def test_the_per_frame_path_gives_the_same_numbers_as_transform(input_links, kind):
    pre = _fitted(kind)
    frame = pre.for_frames(input_links)
    frames = _cir(30, n_links=len(input_links), seed=1)
    fp_index = _fp_index(frames.shape[:2], seed=2) if kind == "complex_residual" else [None] * len(frames)
    frames[3] *= 10  # brighter than training: clipped
    frames[4, 1, 7] = np.nan  # corrupt rows and masked links take the general path
    frames[5, -1, 0] = np.inf
    masks = np.ones((30, len(input_links)), bool)
    masks[6, 0] = masks[7, :] = False
    for cir, mask, fp in zip(frames, masks, fp_index, strict=True):
        for m in (mask, None):
            expected = pre.transform(cir[None], None if m is None else m[None], input_links=input_links,
                                     fp_index=None if fp is None else fp[None])
            got = frame(cir, m, fp)
            assert got.dtype == np.float32 and got.shape == (1, 3, 90)
            np.testing.assert_array_equal(got, expected)
    with pytest.raises(PreprocessingError, match="must have shape"):
        frame(frames[0, :2])


@pytest.mark.parametrize("shape", [(4, 3, 80), (4, 2, 90), (90,)])
def test_bad_shapes_are_refused(shape):
    pre = CirPreprocessor(links=LINKS).fit(_cir(5))
    with pytest.raises(PreprocessingError):
        pre.transform(np.ones(shape, np.complex64))


def test_unfitted_preprocessor_refuses_to_transform():
    with pytest.raises(PreprocessingError, match="not been fitted"):
        CirPreprocessor(links=LINKS).transform(_cir(2))


def _info(pre: CirPreprocessor) -> ModelInfo:
    return ModelInfo(
        links=LINKS,
        first_path_tap=10,
        preprocessing=pre.to_info(),
        io=IoInfo(input_shape=[None, 3, 90]),
    )


def test_model_json_round_trip_rebuilds_the_same_preprocessing(tmp_path):
    cir = _cir(30)
    pre = CirPreprocessor(links=LINKS).fit(cir)
    save_model_info(tmp_path, _info(pre))
    (tmp_path / "model.onnx").write_bytes(b"placeholder")  # load checks it exists, not its content
    loaded = load_model_dir(tmp_path)
    again = CirPreprocessor.from_model_info(loaded.info)
    np.testing.assert_allclose(again.transform(cir), pre.transform(cir), atol=1e-6)
    assert loaded.onnx_path == tmp_path / "model.onnx"


def test_load_model_dir_errors_name_the_problem(tmp_path):
    with pytest.raises(ModelDirError, match="does not exist"):
        load_model_dir(tmp_path / "nope")
    with pytest.raises(ModelDirError, match="no model.json"):
        load_model_dir(tmp_path)
    (tmp_path / "model.json").write_text("{not json")
    with pytest.raises(ModelDirError, match="cannot read"):
        load_model_dir(tmp_path)
    pre = CirPreprocessor(links=LINKS).fit(_cir(5))
    raw = _info(pre).model_dump(mode="json")
    raw["format_version"] = 99
    (tmp_path / "model.json").write_text(json.dumps(raw))
    with pytest.raises(ModelDirError, match="format_version"):
        load_model_dir(tmp_path)
    raw["format_version"] = 1
    raw["io"]["input_shape"] = [None, 14, 90]
    (tmp_path / "model.json").write_text(json.dumps(raw))
    with pytest.raises(ModelDirError, match="input_shape"):
        load_model_dir(tmp_path)
    raw["io"]["input_shape"] = [None, 3, 90]
    (tmp_path / "model.json").write_text(json.dumps(raw))
    with pytest.raises(ModelDirError, match="no model.onnx"):
        load_model_dir(tmp_path)


def test_torch_free_modules_do_not_import_torch():
    code = "import sys, models, pcc.runtime.preprocessing, pcc.runtime.model_dir, pcc.runtime.affine; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_link_subsets_resolve_from_the_recording_layout():
    from pcc.errors import UserError
    from pcc.models.links import resolve_links, subset_names
    from tests.support.synth import LINKS, NODES

    assert subset_names()[0] == "full" and len(subset_names()) == 10
    assert resolve_links("st_1", LINKS) == ["0-1", "1-2", "1-3", "1-4", "1-5"]
    assert len(resolve_links("ac_5", LINKS)) == 10 and len(resolve_links("ac_4", LINKS)) == 6
    assert resolve_links("ac_3", LINKS) == ["0-1", "0-2", "1-2"]
    # synthetic layout: 0-4 and 1-4 are the shortest (3.04 m), the diagonals 0-2 / 1-3 the longest
    assert resolve_links("ac_2_s", LINKS, NODES) == ["0-4"]
    assert resolve_links("ac_2_l", LINKS, NODES) == ["0-2"]
    with pytest.raises(UserError, match="not a known subset"):
        resolve_links("st_9", LINKS)
    with pytest.raises(UserError, match="node coordinates"):
        resolve_links("ac_2_s", LINKS, [])


def test_link_energy_kind_ignores_each_links_level_and_round_trips(tmp_path):
    """A per-link gain (a node's temperature drift, the level control) leaves the input unchanged."""
    cir = _cir(40) * np.array([1.0, 30.0, 0.01])[None, :, None]
    pre = CirPreprocessor(links=LINKS, kind="link_energy").fit(cir)
    x = pre.transform(cir)
    assert x.min() >= 0 and x.max() == pytest.approx(1.0)
    gain = np.array([2.0, 0.5, 7.0])[None, :, None]
    np.testing.assert_allclose(pre.transform(cir[:5] * gain), x[:5], rtol=1e-5)
    # the old kind follows the gain: the level is part of its input
    old = CirPreprocessor(links=LINKS).fit(cir)
    assert not np.allclose(old.transform(cir[:5] * gain), old.transform(cir[:5]))
    save_model_info(tmp_path, _info(pre))
    (tmp_path / "model.onnx").write_bytes(b"placeholder")
    again = CirPreprocessor.from_model_info(load_model_dir(tmp_path).info)
    assert again.kind == "link_energy"
    np.testing.assert_allclose(again.transform(cir), x, atol=1e-6)


def test_model_json_without_a_kind_is_the_old_global_max_kind(tmp_path):
    cir = _cir(20)
    pre = CirPreprocessor(links=LINKS).fit(cir)
    info = json.loads(_info(pre).model_dump_json())
    del info["preprocessing"]["kind"]  # written before kinds existed
    (tmp_path / "model.json").write_text(json.dumps(info))
    (tmp_path / "model.onnx").write_bytes(b"placeholder")
    again = CirPreprocessor.from_model_info(load_model_dir(tmp_path).info)
    assert again.kind == "magnitude_global_max"
    np.testing.assert_allclose(again.transform(cir), np.abs(cir) / np.abs(cir).max(), rtol=1e-6)
    with pytest.raises(PreprocessingError, match="unknown preprocessing kind"):
        CirPreprocessor(links=LINKS, kind="per_frame_max")


def test_complex_residual_subtracts_the_room_it_is_given_and_round_trips(tmp_path):
    """The training day's background travels in model.json; another room's replaces it; the
    per-report phases (sub-tap and carrier) never reach the input."""
    cir = _cir(40)
    fp = _fp_index(cir.shape[:2])
    pre = _complex_residual(cir).fit(cir, fp_index=fp)
    x = pre.transform(cir, fp_index=fp)
    assert x.dtype == np.float32 and x.min() >= 0 and x.max() == pytest.approx(1.0)
    # a random carrier phase and level per report change nothing
    turned = cir * (3.0 * np.exp(2j * np.pi * np.random.default_rng(5).random(cir.shape[:2])))[..., None]
    np.testing.assert_allclose(pre.transform(turned, fp_index=fp), x, atol=1e-5)
    save_model_info(tmp_path, _info(pre))
    (tmp_path / "model.onnx").write_bytes(b"placeholder")
    again = CirPreprocessor.from_model_info(load_model_dir(tmp_path).info)
    assert again.kind == "complex_residual" and again.first_path_tap == 5
    np.testing.assert_array_equal(again.background, pre.background)
    np.testing.assert_array_equal(again.transform(cir, fp_index=fp), x)
    # another room: the input is measured against its background, not the training day's
    from pcc.runtime.background import align_reports

    other_room = np.zeros_like(pre.background)  # nothing to take away: the aligned report itself
    np.testing.assert_allclose(pre.with_background(other_room).transform(cir, fp_index=fp),
                               np.minimum(np.abs(align_reports(cir, fp, 5)) / pre.scale, 1.0), atol=1e-6)
    with pytest.raises(PreprocessingError, match="FP_INDEX"):
        pre.transform(cir)
    with pytest.raises(PreprocessingError, match="empty-room background"):
        CirPreprocessor(links=LINKS, kind="complex_residual")
    with pytest.raises(PreprocessingError, match="no usable report"):
        pre.with_background(np.full_like(pre.background, np.nan))
    with pytest.raises(PreprocessingError, match="subtracts no background"):
        CirPreprocessor(links=LINKS).fit(cir).with_background(other_room)
