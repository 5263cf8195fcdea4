"""`pcc experiment`: the machinery on tiny data (recordings of seconds, one-epoch training, width 8).

The real experiments' figures are in the README; here: a sweep finishes, writes its tables and
plots, resumes from its cache without training again, shares its cache with the other
experiments, and every user mistake is one line and exit 2.
"""

import json

import h5py
import numpy as np
import pytest

from pcc.cli import main
from pcc.errors import UserError
from pcc.models.data import prepare
from pcc.models.experiments import environment, pdr, references, runner, smoothing, windows
from pcc.models.experiments.runner import Recipe, Workspace

TINY = Recipe("tiny", "lite", epochs=1, lr=1e-3, train_minutes=0.4, test_minutes=(0.2, 0.2), width=8)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """A two-window sweep, run once for the module: (its folder, its result)."""
    out = tmp_path_factory.mktemp("exp")
    ws = Workspace(out, TINY, progress=False)
    return out, ws.result("windows", windows.run(ws, windows_s=(2, 10), chart_windows_s=(2, 10)))


def test_two_window_sweep_writes_its_table_and_plots(swept):
    out, result = swept
    assert result["trained"] == 3 and result["simulated"] == 3  # two PCC windows and fp; P0, P1, P2
    table = json.loads((out / "windows.json").read_text())
    rows = {r["window (s)"]: r for r in table["rows"]}
    assert set(rows) == {"2", "10", "fp (no window)", "mean position (no model)"}
    assert rows["10"]["paper P1 MAE"] == 0.28 and rows["fp (no window)"]["paper P2 CE90"] == 0.23
    for r in rows.values():
        assert 0 < r["P1 MAE"] < r["P1 CE90"] and 0 < r["P2 MAE"] < r["P2 CE90"]
    assert result["p1_mae_m"] == [rows["2"]["P1 MAE"], rows["10"]["P1 MAE"]]
    md = (out / "windows.md").read_text()
    assert "| 10 |" in md and "1 epochs at lr 0.001 instead of 500 at 1e-4" in md  # says where it differs
    for name in ("windows-mae", "windows-ce90", "windows-charts-P1", "windows-charts-P2"):
        assert (out / f"{name}.png").stat().st_size > 5_000


def test_rerun_resumes_from_the_cache_and_trains_nothing(swept):
    out, first = swept
    ws = Workspace(out, TINY, progress=False)
    again = ws.result("windows", windows.run(ws, windows_s=(2, 10)))
    assert again["trained"] == 0 and again["simulated"] == 0 and again["reused"] == 3
    assert again["p1_mae_m"] == first["p1_mae_m"]


def test_a_training_cut_short_resumes_from_its_checkpoint(swept, tmp_path):
    out, first = swept
    model = out / "cache" / "tiny" / "models" / "pcc-full-w2"
    (model / "model.json").unlink()  # as if stopped after the last checkpoint, before the export
    ws = Workspace(out, TINY, progress=False)
    again = ws.result("windows", windows.run(ws, windows_s=(2, 10)))
    assert again["trained"] == 1 and again["reused"] == 2
    assert json.loads((model / "model.json").read_text())["training"]["epochs_done"] == 1


def test_cli_shares_the_cache_and_ends_with_one_json_line(swept, monkeypatch, capsys):
    out, _ = swept
    monkeypatch.setattr(runner, "recipe_for", lambda quick, device: TINY)  # the tiny recipe instead of --quick's
    assert main(["experiment", "references", "--out", str(out), "--quick", "--quiet"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["experiment"] == "references" and result["trained"] == 0  # the sweep's 10 s model
    rows = json.loads((out / "references.json").read_text())["rows"]
    assert {r["K"] for r in rows} == set(references.COUNTS)
    assert {r["fit"] for r in rows if r["K"] == 2} == {"similarity"}
    assert all(0 < r["P1 MAE"] for r in rows if r["placement"] != "random" or r["K"] > 2)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["experiment", "nope", "--out", "{d}"], "nope"),
        (["experiment", "windows", "--out", "{d}", "--device", "tpu"], "tpu"),
        (["experiment", "windows", "--out", "{d}", "--fast"], "--fast"),
        (["experiment", "windows"], "--out"),
        (["experiment", "windows", "--out", "{f}"], "{f}"),
    ],
)
def test_bad_names_and_options_are_one_line_and_exit_2(tmp_path, capsys, args, needle):
    f = tmp_path / "a-file"
    f.write_text("x")
    subst = {"{d}": str(tmp_path / "out"), "{f}": str(f)}
    assert main([subst.get(a, a) for a in args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and subst.get(needle, needle) in err[0], err


def test_environment_refuses_without_sessions_or_runs_with_them(swept, tmp_path, capsys):
    if not environment.sessions_supported():
        assert main(["experiment", "environment", "--out", str(tmp_path / "e"), "--quick"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "session" in err[0]
        assert not (tmp_path / "e").exists()  # refused before anything was made
    else:
        ws = Workspace(swept[0], TINY, progress=False)  # the sweep's models: only the session recordings are new
        result = ws.result("environment", environment.run(ws, sessions=(1,)))
        assert result["trained"] == 0 and result["sessions"] == [0, 1] and len(result["pcc_p1_mae_m"]) == 2
        kinds = json.loads((swept[0] / "environment.json").read_text())["rows"]
        assert {"none (session 0)", "node_gain", "all of a session's changes"} <= {r["change"] for r in kinds}


def test_a_changed_recipe_is_refused_in_the_same_cache(tmp_path):
    Workspace(tmp_path, TINY, progress=False)
    with pytest.raises(UserError, match="different recipe"):
        Workspace(tmp_path, Recipe("tiny", "lite", epochs=2, lr=1e-3, train_minutes=0.4, test_minutes=(0.2, 0.2)))


def test_recipes_say_how_they_differ_from_the_paper():
    assert runner.recipe_for(False, "cuda").differences() == ["simulated office (simulator/), not the paper's measured room"]
    quick = runner.recipe_for(True, "cpu")
    assert quick.arch == "lite" and any("epochs" in d for d in quick.differences())
    with pytest.raises(UserError):
        runner.recipe_for(True, "tpu")


def test_the_shipped_recipe_is_make_models_on_six_windows(tmp_path):
    shipped = runner.recipe_for("shipped", "cpu")
    assert (shipped.train_minutes, shipped.epochs, shipped.batch_size, shipped.lr) == (32, 12, 32, 1e-3)
    assert shipped.normalise == "complex_residual" and shipped.test_minutes == (5, 5)
    assert shipped.windows_s == (1, 2, 3, 5, 10, 40)
    said = " ".join(shipped.differences())
    assert "batch 32" in said and "complex_residual" in said and "windows 1, 2, 3, 5, 10, 40 s" in said
    assert runner.recipe_for("shipped", "cuda").arch == "paper"
    with pytest.raises(UserError, match="recipe"):
        runner.recipe_for("slow", "cpu")
    # a cache stamped before the recipe had these fields is the same recipe
    Workspace(tmp_path, TINY, progress=False)
    stamp = tmp_path / "cache" / "tiny" / "recipe.json"
    old = json.loads(stamp.read_text())
    for field in ("normalise", "empty_room_minutes", "windows_s"):
        del old[field]
    stamp.write_text(json.dumps(old))
    Workspace(tmp_path, TINY, progress=False)


def test_a_residual_recipe_trains_on_the_empty_room_and_sweeps_its_own_windows(tmp_path):
    tiny = Recipe("tiny-residual", "lite", epochs=1, lr=1e-3, train_minutes=0.4, test_minutes=(0.2, 0.2), width=8,
                  normalise="complex_residual", empty_room_minutes=0.1, windows_s=(10.0,))
    ws = Workspace(tmp_path, tiny, progress=False)
    result = ws.result("windows", windows.run(ws, chart_windows_s=(10,)))
    assert result["windows_s"] == [10.0] and result["trained"] == 2 and result["simulated"] == 4  # + the empty room
    info = json.loads((tmp_path / "cache" / "tiny-residual" / "models" / "pcc-full-w10" / "model.json").read_text())
    assert info["preprocessing"]["kind"] == "complex_residual"
    fp = json.loads((tmp_path / "cache" / "tiny-residual" / "models" / "fp-full" / "model.json").read_text())
    assert fp["preprocessing"]["kind"] == "magnitude_global_max"  # the baseline keeps plain magnitudes


def test_degraded_velocity_has_the_asked_errors():
    t = np.arange(0, 120, 0.025)
    v = np.tile([1.0, 0.0], (len(t), 1))
    scaled = pdr.degrade_velocity(t, v, scale_error=0.1)
    assert np.allclose(np.hypot(*scaled.T), 1.1, atol=1e-6)
    turned = pdr.degrade_velocity(t, v, drift_dpm=10.0)
    minute = np.searchsorted(t, 60.0)
    assert np.degrees(np.arctan2(turned[minute, 1], turned[minute, 0])) == pytest.approx(10.0, abs=0.01)
    noisy = pdr.degrade_velocity(t, v, noise_mps=0.2, seed=3)
    assert np.std(noisy[:, 1]) == pytest.approx(0.2, rel=0.05)


def test_linked_recording_shares_the_cirs_and_has_its_own_velocity(swept):
    out, _ = swept
    base = out / "cache" / "tiny" / "recordings" / "P1-0.2min-seed1.h5"
    with h5py.File(base, "r") as f:
        v = f["velocity"][...]
    # an external link resolves relative to the linking file: keep both in one folder
    linked = base.with_name("linked-test.h5")
    pdr.linked_recording(linked, base, 2 * v)
    a, b = prepare(base), prepare(linked)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.position, b.position)
    assert np.allclose(b.velocity, 2 * a.velocity)
    linked.unlink()


def test_spread_references_cover_the_zone_better_than_the_first_frames():
    rng = np.random.default_rng(0)
    pos = np.cumsum(rng.normal(0, 0.05, (4000, 2)), axis=0)

    def worst_gap(idx):
        return np.max(np.min(np.linalg.norm(pos[:, None] - pos[idx][None], axis=2), axis=1))

    idx = references.spread_indices(pos, 10)
    assert len(np.unique(idx)) == 10
    assert worst_gap(idx) < 0.5 * worst_gap(np.arange(10))


def test_the_gateway_kalman_smooths_a_noisy_track():
    t = np.arange(0, 60, 0.025)
    truth = np.column_stack([np.cos(t / 10), np.sin(t / 10)]) * 3
    noisy = truth + np.random.default_rng(1).normal(0, 0.25, truth.shape)
    smoothed = smoothing.smooth(t, noisy, 1.0, 0.25)
    err = lambda est: np.mean(np.linalg.norm(est - truth, axis=1))  # noqa: E731
    assert err(smoothed) < 0.6 * err(noisy)


def test_change_kinds_from_the_environment_records():
    move = {"kind": "move", "object": "cabinet", "dx_m": 0.3, "dy_m": -0.1}
    assert environment.change_kind(move) == "move"
    assert environment.describe_change(move) == "move object=cabinet, dx_m=0.3, dy_m=-0.1"
    assert environment.change_kind("door") == "door"
    gains = [{"kind": "node_gain", "node": i, "gain_db": 0.1} for i in range(6)]
    assert environment.describe_changes([move, *gains]) == "move object=cabinet, dx_m=0.3, dy_m=-0.1; node_gain x6"
