"""bench/check_figures.py: the figures docs/results.md and README.md state are found, the README's headline
repeats docs/results.md, and a moved figure fails."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("check_figures", ROOT / "bench" / "check_figures.py")
cf = importlib.util.module_from_spec(_spec)
sys.modules["check_figures"] = cf  # dataclasses look their module up
_spec.loader.exec_module(cf)


def test_every_figure_is_stated_where_it_says():
    texts = cf.read_docs(cf.FIGURES)
    missing = [(f.name, f.doc.name) for f in cf.FIGURES if f.stated(texts[f.doc]) is None]
    assert not missing, f"no longer stated: {missing}: update bench/check_figures.py with it"
    assert {f.doc for f in cf.FIGURES} == {cf.README, cf.RESULTS}


def test_the_readme_headline_states_what_docs_results_states():
    texts = cf.read_docs(cf.FIGURES)
    by_name = {f.name: f for f in cf.FIGURES}
    headline = [f for f in cf.FIGURES if f.doc == cf.README]
    assert len(headline) == 4  # MAE and CE90, P1 and P2
    for f in headline:
        full = by_name[f.name.removesuffix(cf.HEADLINE)]
        assert full.doc == cf.RESULTS and f.stated(texts[f.doc]) == full.stated(texts[full.doc]), f.name


def test_a_figure_that_moved_past_its_tolerance_fails(tmp_path):
    text = "| latency | 4.0 ms |\n| rate | 1,720 frames/s |"
    lat = cf.Figure("latency", r"\| latency \| ([\d.]+) ms \|", lambda work: 4.3, abs_tol=0.5)
    rate = cf.Figure("rate", r"\| rate \| ([\d,]+) frames/s \|", lambda work: 900.0, rel_tol=0.5, lower_bound_only=True)
    texts = {cf.RESULTS: text}
    rows, status = cf.check([lat, rate], texts, tmp_path)
    assert status == 0 and [r["status"] for r in rows] == ["OK", "OK"] and rows[1]["stated"] == 1720
    moved = cf.Figure("latency", lat.row, lambda work: 5.0, abs_tol=0.5)
    slow = cf.Figure("rate", rate.row, lambda work: 800.0, rel_tol=0.5, lower_bound_only=True)
    rows, status = cf.check([moved, slow], texts, tmp_path)
    assert status == 1 and [r["status"] for r in rows] == ["MOVED", "MOVED"]
    gone = cf.Figure("gone", r"\| gone \| ([\d.]+) \|", lambda work: 1.0)
    rows, status = cf.check([gone], texts, tmp_path)
    assert status == 2 and rows[0]["status"] == "NOT STATED" and rows[0]["doc"] == "docs/results.md"
