"""The gateway's per-frame preprocessing, each kind side by side in one run (make bench).

    .venv/bin/python -m pytest -q -m slow -s bench/test_preprocessing_speed.py

`FramePreprocessor` (what `LoadedModel.tensor` calls for every superframe) on the same simulated
frames, for `magnitude_global_max`, `link_energy` and the shipped `complex_residual`, whose report
alignment (two FFTs of 14 x 180 points, `runtime/background.py`) is most of its cost; and the
alignment alone. Microseconds a frame, median of five rounds; the ratios are to the plain kind in
the same run, since this machine's speed changes from minute to minute.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

ROUNDS, FRAMES = 5, 400


def _per_frame_us(fn, frames) -> float:
    rounds = []
    for _ in range(ROUNDS):
        t0 = time.perf_counter()
        for args in frames:
            fn(*args)
        rounds.append((time.perf_counter() - t0) / len(frames) * 1e6)
    return float(np.median(rounds))


@pytest.mark.slow
def test_per_frame_preprocessing_of_each_kind():
    from pcc.runtime.background import align_reports, empty_room_background
    from pcc.runtime.preprocessing import CirPreprocessor
    from pcc.simulator import load_person, load_scenario, simulate_recording

    rec = simulate_recording(load_scenario("office"), load_person("P1"), minutes=FRAMES / 40 / 60, seed=3, pdr=False)
    cir, fp, links, first = rec.cir, rec.extras["fp_index"], rec.meta.links, rec.meta.first_path_tap
    mask = np.ones(len(links), bool)
    background = empty_room_background(align_reports(cir, fp, first))
    kinds = {
        "magnitude_global_max": CirPreprocessor(links=links).fit(cir),
        "link_energy": CirPreprocessor(links=links, kind="link_energy").fit(cir),
        "complex_residual": CirPreprocessor(links=links, kind="complex_residual", background=background,
                                            first_path_tap=first).fit(cir, fp_index=fp),
    }
    us = {}
    for name, pre in kinds.items():
        frame = pre.for_frames(links)
        us[name] = _per_frame_us(frame, [(cir[i], mask, fp[i]) for i in range(len(cir))])
    us["align_reports alone"] = _per_frame_us(align_reports, [(cir[i], fp[i], first) for i in range(len(cir))])
    base = us["magnitude_global_max"]
    print("\n| per frame | us | x plain |\n| --- | --- | --- |")
    for name, value in us.items():
        print(f"| {name} | {value:.1f} | {value / base:.1f} |")
    print(json.dumps({k: round(v, 1) for k, v in us.items()}))
    assert us["complex_residual"] < 25_000  # a frame is 25 ms: the preprocessing alone must leave room
